"""The refinement's second look: the pixels it left unrefined, again without the pre-blur."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ocfn.errors import FrameError
from ocfn.refine import RefineParams, refine_with_mask, second_look
from ocfn.stereo import DisparityRange, compute_disparity
from ocfn.verify import VerifyParams

H, W = 96, 240
TRUE_PX = 20.3
SPLIT = W // 2  # coarse texture left of it, fine grain right of it


def band(rng: np.random.Generator, fmin: float, fmax: float, n: int = 200):
    """A sum of ``n`` random cosines with frequencies in [fmin, fmax] rad/px, as f(x, y)."""
    ang = rng.uniform(0, 2 * np.pi, n)
    freq = rng.uniform(fmin, fmax, n)
    u, v, ph = freq * np.cos(ang), freq * np.sin(ang), rng.uniform(0, 2 * np.pi, n)

    def at(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = np.zeros(np.broadcast(x, y).shape)
        for k in range(n):
            out += np.cos(u[k] * x + v[k] * y + ph[k])
        return out / np.sqrt(n / 2)

    return at


def two_grain_pair(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """12-bit views of a fronto-parallel plane at TRUE_PX: coarse texture on the part of the
    scene left of SPLIT, fine grain (2.0-2.6 rad/px, which a sigma-1 pre-blur attenuates
    about 20 times) right of it. The right pixel x sees the scene point x + d."""
    coarse, fine = band(rng, 0.2, 0.6), band(rng, 2.0, 2.6)
    yy, xx = np.mgrid[:H, :W].astype(np.float64)
    views = []
    for scene_x in (xx, xx + TRUE_PX):
        im = np.where(scene_x < SPLIT, coarse(scene_x, yy), fine(scene_x, yy))
        views.append(np.clip(np.round(2048 + 300 * im + rng.normal(0, 1.0, im.shape)),
                             0, 4095).astype(np.uint16))
    return views[0], views[1]


@pytest.fixture
def pair(rng):
    return two_grain_pair(rng)


# the texture test set so that the pre-blurred fine grain fails it and the unblurred passes
# (without the contrast equalisation, the default: it would lift the blurred grain's weak
# contrast to the coarse texture's and hide the pre-blur's loss from the texture test)
PARAMS = RefineParams(min_texture=0.4, normalise=False)
FINE = (slice(12, -12), slice(SPLIT + 20, -12))
COARSE = (slice(12, -12), slice(40, SPLIT - 10))


def test_the_second_look_refines_what_the_pre_blur_lost(pair):
    left, right = pair
    start = compute_disparity(left, right, DisparityRange(16, 16))
    first, refined = refine_with_mask(left, right, start, PARAMS)
    assert refined[FINE].mean() < 0.1  # blurred, the grain is below the texture threshold
    assert refined[COARSE].mean() > 0.9
    out, looked = second_look(left, right, start, first, refined, PARAMS)
    assert not (looked & refined).any()
    assert looked[FINE].mean() > 0.9
    err = (out - TRUE_PX)[FINE][looked[FINE]]
    sgbm = (start - TRUE_PX)[FINE][looked[FINE]]
    # unblurred, the spline's interpolation bias at 0.3-0.4 cycles/px shows (+0.016 px here,
    # what the pre-blur is for: these are answers, not measurements), far below SGBM's
    assert abs(err.mean()) < 0.03
    assert np.sqrt(np.mean(err ** 2)) < 0.2 * np.sqrt(np.mean(sgbm ** 2))
    # what the first run refined is kept bit for bit, and nothing else moves
    np.testing.assert_array_equal(out[refined], first[refined])
    untouched = ~looked & ~refined
    np.testing.assert_array_equal(np.isnan(out[untouched]), np.isnan(first[untouched]))


def test_nothing_to_look_at_returns_the_first_run(pair):
    left, right = pair
    start = compute_disparity(left, right, DisparityRange(16, 16))
    first, refined = refine_with_mask(left, right, start, PARAMS)
    unblurred = RefineParams(min_texture=0.4, normalise=False, sigma=0.0)
    out, looked = second_look(left, right, start, first, refined, unblurred)
    assert not looked.any()  # the first run had no pre-blur: a second would be the same
    np.testing.assert_array_equal(out, first)
    everything = np.isfinite(start)
    out, looked = second_look(left, right, start, first, everything, PARAMS)
    assert not looked.any()


def test_shapes_must_agree(pair):
    left, right = pair
    start = np.full((H, W), TRUE_PX, np.float32)
    with pytest.raises(FrameError, match="equal shapes"):
        second_look(left, right, start, start[:, :-1], np.zeros((H, W), bool))


def test_the_pipeline_keeps_the_second_look_out_of_measurements(pair):
    from ocfn.calibration import Calibration
    from ocfn.pipeline import PipelineOptions, run_pipeline_rectified

    left, right = pair
    f_px, base_mm = 1000.0, 10.0
    cal = Calibration.from_dict({
        "format": "ocfn-calibration/1", "raw_size": [2 * W, H], "pixel_pitch_mm": 0.005,
        "left": {"roi": [0, 0, W, H], "K": [[f_px, 0, W / 2], [0, f_px, H / 2], [0, 0, 1]],
                 "dist": [0.0] * 5},
        "right": {"roi": [W, 0, W, H], "K": [[f_px, 0, W / 2], [0, f_px, H / 2], [0, 0, 1]],
                  "dist": [0.0] * 5},
        "R": np.eye(3).tolist(), "T": [-base_mm, 0.0, 0.0], "metadata": {}})
    near, far = f_px * base_mm / 40.0, f_px * base_mm / 8.0
    options = PipelineOptions(depth_range_mm=(near, far), min_region_px=50,
                              refinement=dataclasses.replace(PARAMS, second_look=True),
                              verify=VerifyParams(normalise=False))
    result = run_pipeline_rectified(left, right, cal, options)
    assert result.second_look is not None and result.refined is not None
    assert result.second_look[FINE].mean() > 0.5
    assert not (result.second_look & result.refined).any()
    measured = result.measured_stereo_depth()
    assert np.isnan(measured[result.second_look]).all()
    assert np.isfinite(result.stereo_depth[result.second_look]).all()
    summary = result.summary()
    assert summary["second_look_fraction"] == pytest.approx(result.second_look.mean())
    assert "second_look" in result.timings_s
    plain = run_pipeline_rectified(left, right, cal, PipelineOptions(
        depth_range_mm=(near, far), min_region_px=50, refinement=PARAMS,
        verify=VerifyParams(normalise=False)))
    assert plain.second_look is None and plain.summary()["second_look_fraction"] is None
    # the measured pixels are the same estimates; the match verification, whose windows now
    # also hold the second look's answers, decides a few of them differently
    both = plain.refined & result.refined
    assert (plain.refined == result.refined).mean() > 0.995
    np.testing.assert_array_equal(plain.disparity[both], result.disparity[both])
