"""End-to-end tests of ``ocfn.pipeline`` on a small rendered stereo scene with known depth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ocfn.calibration import Calibration
from ocfn.errors import FrameError, ModelError, NoStereoMatchesError
from ocfn.pipeline import DepthResult, PipelineOptions, run_pipeline, run_pipeline_rectified
from tests.helpers.onnx_models import mean_model
from tests.helpers.stereo_scene import (
    B_MM,
    F_PX,
    HEIGHT,
    WIDTH,
    calibration,
    raw_frame,
    render_view,
)
from tests.helpers.textures import blurred_texture

FAST = PipelineOptions(refine=False)


def _interior_error(result, truth):
    inner = np.zeros(truth.shape, bool)
    inner[10:-10, 60:-10] = True  # right of the band that the disparity search cannot reach
    edges = cv2.dilate((cv2.Laplacian(truth, cv2.CV_32F) != 0).astype(np.uint8), np.ones((9, 9)))
    inner &= edges == 0
    return np.abs(result.depth[inner] - truth[inner])


def test_rectified_pair_gives_metric_depth(scene):
    left, right, truth = scene
    result = run_pipeline_rectified(left, right, calibration(), FAST)
    assert isinstance(result, DepthResult)
    for name in ("depth", "stereo_depth", "confidence", "disparity"):
        array = getattr(result, name)
        assert array.shape == truth.shape and array.dtype == np.float32, name
    assert np.isfinite(result.depth).all()
    assert 0.0 <= result.confidence.min() and result.confidence.max() <= 1.0
    assert np.median(_interior_error(result, truth)) < 0.5  # mm at 240–300 mm
    assert result.valid_fraction > 0.6
    assert result.fit["n"] == int(np.isfinite(result.stereo_depth).sum())
    np.testing.assert_array_equal(result.R1, np.eye(3))
    assert result.P1.shape == (3, 4) and result.P1[0, 0] == F_PX


def test_raw_frame_gives_the_same_depth_and_a_summary(scene):
    left, right, truth = scene
    cal = calibration()
    result = run_pipeline(raw_frame(left, right, cal), cal, FAST)
    assert np.median(_interior_error(result, truth)) < 0.5
    summary = result.summary()
    assert summary["fit"]["n"] == result.fit["n"] and summary["mono"] == "guided"
    assert set(summary["timings_s"]) >= {
        "rectify", "setup", "stereo", "prefilter", "refine", "verify", "clean", "depth", "mono",
        "fit", "confidence", "smoothing", "interpolation", "blend", "fusion_checks", "total",
    }  # fmt: skip
    # the stages account for the whole run (nothing untimed between them but bookkeeping)
    stages = sum(v for k, v in summary["timings_s"].items() if k != "total")
    assert stages * 0.99 <= summary["timings_s"]["total"] <= stages * 1.01 + 0.005
    assert np.array(summary["P1"]).shape == (3, 4) and np.array(summary["R1"]).shape == (3, 3)
    assert 0 < summary["valid_fraction"] <= 1


def test_eight_bit_colour_and_refined_input(scene):
    left, right, truth = scene
    cal = calibration()
    frame8 = (raw_frame(left, right, cal) // 16).astype(np.uint8)
    colour = cv2.cvtColor(frame8, cv2.COLOR_GRAY2BGR)
    result = run_pipeline(colour, cal, PipelineOptions(mono="none", fusion="paper"))
    assert np.median(_interior_error(result, truth)) < 0.5
    assert result.fit["a"] == pytest.approx(1.0) and result.fit["b"] == pytest.approx(0.0, abs=1e-6)


def test_frame_size_mismatch_and_non_finite_input(scene):
    left, right, _ = scene
    cal = calibration()
    with pytest.raises(FrameError, match="raw_size"):
        run_pipeline(np.zeros((10, 10), np.uint16), cal, FAST)
    bad = raw_frame(left, right, cal).astype(np.float32)
    bad[50, 50] = np.nan
    with pytest.raises(FrameError, match="NaN or inf"):
        run_pipeline(bad, cal, FAST)
    with pytest.raises(FrameError, match="calibration's view size"):
        run_pipeline_rectified(left[:, :-1], right[:, :-1], cal, FAST)
    with pytest.raises(FrameError, match="dtype"):
        run_pipeline(raw_frame(left, right, cal).astype(np.int32), cal, FAST)


def test_no_stereo_matches_is_a_clear_error_or_a_stereo_free_result(tmp_path):
    flat = np.full((HEIGHT, WIDTH), 1000, dtype=np.uint16)
    with pytest.raises(NoStereoMatchesError, match="no valid disparity.*needs stereo"):
        run_pipeline_rectified(flat, flat, calibration(), FAST)
    model = mean_model(tmp_path / "mean.onnx")
    result = run_pipeline_rectified(
        flat, flat, calibration(), PipelineOptions(mono=f"onnx:{model}", refine=False)
    )
    assert result.fit["n"] == 0 and not result.depth_is_metric
    assert any("no stereo match" in w for w in result.warnings)
    assert np.isfinite(result.depth).all() and (result.confidence == 1).all()


def test_bad_model_fails_before_any_stereo_work(scene, tmp_path):
    left, right, _ = scene
    with pytest.raises(ModelError, match="not found"):
        run_pipeline_rectified(
            left, right, calibration(), PipelineOptions(mono=f"onnx:{tmp_path / 'x.onnx'}")
        )


def test_options_are_validated():
    with pytest.raises(ValueError, match="fusion"):
        PipelineOptions(fusion="average")
    with pytest.raises(ValueError, match="0 < min < max"):
        PipelineOptions(depth_range_mm=(300.0, 200.0))
    with pytest.raises(ValueError, match=r"\(min, max\)"):
        PipelineOptions(depth_range_mm="near")
    with pytest.raises(ValueError, match="min_region_px"):
        PipelineOptions(min_region_px=-1)
    with pytest.raises(ValueError, match="mono"):
        PipelineOptions(mono="")
    assert PipelineOptions(depth_range_mm=[200, 300]).depth_range_mm == (200.0, 300.0)


@pytest.mark.slow
def test_full_size_frame_end_to_end():
    """One 1200×1200 px per view raw frame of the reference rig, every stage on."""
    rng = np.random.default_rng(11)
    texture = cv2.GaussianBlur(rng.random((1400, 1400)).astype(np.float32), (0, 0), 3.0)
    texture = np.clip((texture - texture.mean()) / texture.std() * 0.18 + 0.5, 0.02, 0.98)
    planes = [(300.0, None), (230.0, (-12.0, -10.0, 14.0, 16.0))]
    size, f_px = (1200, 1200), 4401.6
    left, truth = render_view(planes, texture * 1.0, shift_mm=0.0, size=size, f_px=f_px)
    right, _ = render_view(planes, texture * 1.0, shift_mm=B_MM, size=size, f_px=f_px)
    K = [[f_px, 0.0, 600.0], [0.0, f_px, 600.0], [0.0, 0.0, 1.0]]
    cal = Calibration.from_dict(
        {
            "format": "ocfn-calibration/1",
            "raw_size": [2500, 1220],
            "pixel_pitch_mm": 0.0024,
            "left": {"roi": [10, 10, 1200, 1200], "K": K, "dist": [0] * 5},
            "right": {"roi": [1290, 10, 1200, 1200], "K": K, "dist": [0] * 5},
            "R": np.eye(3).tolist(),
            "T": [-B_MM, 0.0, 0.0],
            "metadata": {"depth_range_mm": [200.0, 340.0]},
        }
    )
    frame = np.zeros((1220, 2500), dtype=np.uint16)
    frame[10:1210, 10:1210] = np.round(left * 3000 + 300)
    frame[10:1210, 1290:2490] = np.round(right * 3000 + 300)
    result = run_pipeline(frame, cal)
    assert result.depth.shape == (1200, 1200) and result.valid_fraction > 0.8
    inner = np.abs(result.depth - truth)[50:-50, 150:-50]
    assert np.median(inner) < 0.1  # mm at 230–300 mm
    assert result.fit["n"] > 1_000_000 and result.timings_s["total"] > 0


def test_package_exports_resolve():
    import ocfn

    for name in ocfn.__all__:
        assert getattr(ocfn, name) is not None, name
    assert ocfn.run_pipeline is run_pipeline
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        ocfn.nothing  # noqa: B018


def test_plain_surface_gives_no_gross_stereo_mismatches():
    # a textured wall at 300 mm and, in front of it, a plain sheet at 240 mm whose only texture
    # is sensor noise, independent in the two views: SGBM still reports disparities on the
    # sheet; the refinement's rejection and the match verification must drop the wrong ones
    rng = np.random.default_rng(11)
    texture = blurred_texture(rng)  # the same generator then gives the sensor noise
    planes = [(300.0, None), (240.0, (-5.0, -3.5, 4.0, 3.5))]
    left, truth = render_view(planes, texture, shift_mm=0.0)
    right, _ = render_view(planes, texture, shift_mm=B_MM)
    # 12 px from its outline: nearer, windows see the wall and take its disparity (fattening)
    sheet = cv2.erode((truth == 240.0).astype(np.uint8), np.ones((25, 25))).astype(bool)
    views = []
    for image, depth in ((left, truth), (right, render_view(planes, texture, shift_mm=B_MM)[1])):
        image = np.where(depth == 240.0, np.float32(0.8), image)
        views.append(np.clip(np.round(image * 3000 + 400 + rng.normal(0, 25, image.shape)),
                             0, 4095).astype(np.uint16))
    cal = calibration()

    def gross_share(options):
        """Share of the sheet's pixels that carry a stereo depth more than 2 mm off."""
        result = run_pipeline_rectified(*views, cal, options)
        error = np.abs(result.stereo_depth[sheet] - truth[sheet])
        return float(np.mean(error > 2.0))  # NaN compares False: no depth is no mismatch

    from ocfn.refine import RefineParams

    before = gross_share(PipelineOptions(verify=None, refinement=RefineParams(on_reject="keep")))
    after = gross_share(PipelineOptions())
    assert before > 0.3  # the failure this guards against
    assert after < 0.005


def test_kept_start_values_are_answers_but_never_measured(scene):
    # on_reject="start": the pixels the refinement does not refine keep SGBM's value in the
    # disparity and the stereo depth (the fusion uses them); measurements see refined pixels
    from ocfn.refine import RefineParams

    left, right, _ = scene
    cal = calibration()
    default = run_pipeline_rectified(left, right, cal)
    kept = run_pipeline_rectified(left, right, cal,
                                  PipelineOptions(refinement=RefineParams(on_reject="start")))
    for result in (default, kept):
        assert result.refined is not None and result.refined.dtype == bool
        assert not result.refined[~np.isfinite(result.stereo_depth)].any()
        measured = result.measured_stereo_depth()
        np.testing.assert_array_equal(np.isfinite(measured), result.refined)
        np.testing.assert_array_equal(measured[result.refined],
                                      result.stereo_depth[result.refined])
        assert result.summary()["refined_fraction"] == pytest.approx(result.refined.mean())
    # "nan" (the default): every answer is refined
    np.testing.assert_array_equal(default.refined, np.isfinite(default.stereo_depth))
    assert (np.isfinite(kept.stereo_depth) & ~kept.refined).any()
    assert np.isfinite(kept.stereo_depth).sum() > np.isfinite(default.stereo_depth).sum()
    # without the refinement every answer is SGBM's and the whole stereo depth is measured
    plain = run_pipeline_rectified(left, right, cal, FAST)
    np.testing.assert_array_equal(plain.measured_stereo_depth(), plain.stereo_depth)
