"""The depth range found by a coarse pass: the band holds the scene, the search is narrow."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from ocfn.autorange import allowed_disparities, coarse_disparity, find_search_range
from ocfn.calibration import Calibration
from ocfn.pipeline import PipelineOptions, run_pipeline_rectified
from ocfn.rectified_calib import rectified_calibration
from ocfn.rectify import rectified_geometry
from tests.helpers.stereo_scene import B_MM, F_PX, render_view

SIZE = (640, 480)


@pytest.fixture(scope="module")
def near_pair():
    """A 640x480 pair whose scene lies at 96-113 px of disparity (85-100 mm)."""
    rng = np.random.default_rng(5)
    texture = cv2.GaussianBlur(rng.random((1400, 1400)).astype(np.float32), (0, 0), 2.5)
    texture = (texture - texture.min()) / (texture.max() - texture.min())
    z_near, z_far = F_PX * B_MM / 113.0, F_PX * B_MM / 96.0
    planes = [(z_far, None), (z_near, (-1.5, -1.0, 1.0, 1.2))]
    left, depth = render_view(planes, texture, shift_mm=0.0, size=SIZE)
    right, _ = render_view(planes, texture, shift_mm=B_MM, size=SIZE)
    to12 = lambda img: np.round(img * 3000 + 400).astype(np.uint16)  # noqa: E731
    return to12(left), to12(right), depth


def _cal(metadata=None) -> Calibration:
    return rectified_calibration(fx_px=F_PX, cx_left_px=SIZE[0] / 2, cx_right_px=SIZE[0] / 2,
                                 cy_px=SIZE[1] / 2, baseline_mm=B_MM, size_px=SIZE,
                                 metadata=metadata or {})


def test_allowed_interval_from_the_calibration():
    geometry = rectified_geometry(_cal())
    assert allowed_disparities(geometry, {}) == (0.0, 320.0)  # to half the view width
    assert allowed_disparities(geometry, {"disparity_limits_px": [4, 90]}) == (4.0, 90.0)
    with pytest.raises(ValueError, match="disparity_limits_px"):
        allowed_disparities(geometry, {"disparity_limits_px": [9, 3]})
    shifted = replace(geometry, doffs_px=50.0, size=(2000, 100))
    assert allowed_disparities(shifted) == (-50.0, 462.0)  # infinity at -doffs; 512 at most


def test_coarse_pass_sees_the_whole_view_despite_the_blind_band(near_pair):
    left, right, depth = near_pair
    coarse, scale = coarse_disparity(left, right, (0.0, 320.0))
    assert scale == 4 and coarse.shape == (120, 160)  # 320 px of search: at most 96 coarse
    # SGBM reports nothing in its first max-disparity columns; the padding moves that band
    # off the view: matches start where the right view's pixel exists (x >= d)
    columns = np.nonzero(np.isfinite(coarse).any(axis=0))[0]
    assert columns.min() < 113 // scale + 10
    values = coarse[np.isfinite(coarse)]
    assert np.mean(np.abs(values - 104.5) < 12) > 0.95


def test_the_band_holds_the_scene_and_the_result_is_metric(near_pair):
    left, right, depth = near_pair
    found = find_search_range(left, right, rectified_geometry(_cal()), {})
    low, high = found.search.accept_px
    assert low <= 96.0 and high >= 113.0 and high - low < 60.0
    assert found.search.num_disparities <= 80  # of the 320 allowed
    result = run_pipeline_rectified(left, right, _cal(), PipelineOptions(refine=False))
    assert result.depth_is_metric and result.warnings == []
    assert result.depth_range["source"] == "auto"
    inner = np.zeros(depth.shape, bool)
    inner[20:-20, 150:-20] = True
    assert np.median(np.abs(result.depth - depth)[inner]) < 0.2  # mm at 85-100 mm


def test_the_old_default_range_is_refused_as_not_metric(near_pair):
    left, right, _ = near_pair
    # 150-500 mm (19-64 px), the range that used to be assumed: the scene lies beyond it
    options = PipelineOptions(refine=False, depth_range_mm=(150.0, 500.0))
    result = run_pipeline_rectified(left, right, _cal(), options)
    assert not result.depth_is_metric
    assert result.depth_range["source"] == "option"
    # SGBM's false matches on this texture spread evenly over 19-64 px (none pile at the ends)
    # and the guided prior follows them: only the coarse pass shows where the scene is
    assert result.checks["scene_in_range"] is False
    assert result.depth_range["coarse_inside_fraction"] < 0.05
    assert any("% of the scene" in w and "misses the scene" in w for w in result.warnings)


def test_a_calibration_range_wins_over_auto(near_pair):
    left, right, _ = near_pair
    result = run_pipeline_rectified(left, right, _cal({"depth_range_mm": [80.0, 110.0]}),
                                    PipelineOptions(refine=False))
    assert result.depth_range["source"] == "calibration"
    assert result.summary()["depth_range_mm"] == [80.0, 110.0]
    forced = run_pipeline_rectified(left, right, _cal({"depth_range_mm": [80.0, 110.0]}),
                                    PipelineOptions(refine=False, depth_range_mm="auto"))
    assert forced.depth_range["source"] == "auto"


def _fake_coarse(coarse: np.ndarray, scale: int):
    """A stand-in for :func:`coarse_disparity` that returns a chosen coarse map."""
    def fake(left, right, allowed_px, **kwargs):
        return coarse.copy(), scale
    return fake


def test_the_band_is_the_extent_of_the_cleaned_matches_plus_the_coarse_uncertainty(monkeypatch):
    import ocfn.autorange as autorange

    scale = 2  # the pipeline's 200 px region is 50 coarse px
    coarse = np.full((100, 300), np.nan, np.float32)
    coarse[10:90, 100:150] = np.linspace(40.3, 49.6, 50, dtype=np.float32)[None, :]
    coarse[20:27, 200:207] = 150.0  # 49 coarse px, isolated: smaller than one region, dropped
    coarse[50:51, 150:165] = 120.0  # touching the large region: kept, as the pipeline keeps it
    monkeypatch.setattr(autorange, "coarse_disparity", _fake_coarse(coarse, scale))
    geometry = rectified_geometry(_cal())
    found = find_search_range(None, None, geometry, {"disparity_limits_px": [0, 200]})
    assert found.min_region_coarse_px == 50
    assert found.found_px == pytest.approx((40.3, 120.0), abs=1e-4)
    # widened by 1.5 coarse px (3 px) each side, rounded out to whole px
    assert found.search.accept_px == (37.0, 123.0)
    assert found.matches == 80 * 50 + 15
    assert found.to_dict()["coarse_min_region_px"] == 50

    coarse[20:27, 200:208] = 150.0  # 56 coarse px: one region's worth, it counts
    monkeypatch.setattr(autorange, "coarse_disparity", _fake_coarse(coarse, scale))
    found = find_search_range(None, None, geometry, {"disparity_limits_px": [0, 200]})
    assert found.search.accept_px == (37.0, 153.0)
    # a smaller region size for the pipeline is followed at the coarse scale
    coarse[20:27, 200:208] = np.nan
    coarse[20:23, 200:204] = 150.0  # 12 coarse px
    monkeypatch.setattr(autorange, "coarse_disparity", _fake_coarse(coarse, scale))
    assert find_search_range(None, None, geometry, {"disparity_limits_px": [0, 200]}
                             ).search.accept_px == (37.0, 123.0)
    loose = find_search_range(None, None, geometry, {"disparity_limits_px": [0, 200]},
                              min_region_px=40)
    assert loose.min_region_coarse_px == 10 and loose.search.accept_px == (37.0, 153.0)


def test_matches_pinned_to_the_ends_of_the_search_do_not_count(monkeypatch):
    import ocfn.autorange as autorange

    coarse = np.full((100, 100), np.nan, np.float32)
    coarse[10:90, 40:60] = 60.0
    coarse[10:90, 60:90] = 1.0  # within one coarse pixel (2 px) of the low end: pinned
    monkeypatch.setattr(autorange, "coarse_disparity", _fake_coarse(coarse, 2))
    found = find_search_range(None, None, rectified_geometry(_cal()),
                              {"disparity_limits_px": [0, 200]})
    assert found.search.accept_px == (57.0, 63.0)


def test_a_region_confined_to_the_strip_the_right_view_misses_does_not_count(monkeypatch):
    import ocfn.autorange as autorange

    scale = 2
    coarse = np.full((100, 200), np.nan, np.float32)
    coarse[10:90, 60:150] = 60.0  # the scene, at 60 px: columns < 60 px may lack a partner
    coarse[10:90, 2:20] = 20.0  # columns 4..39 px: all inside that strip, dropped
    monkeypatch.setattr(autorange, "coarse_disparity", _fake_coarse(coarse, scale))
    geometry = rectified_geometry(_cal())
    limits = {"disparity_limits_px": [0, 200]}
    assert find_search_range(None, None, geometry, limits).search.accept_px == (57.0, 63.0)
    coarse[10:90, 2:35] = 20.0  # now reaching column 69 px, past the strip: seen by both views
    monkeypatch.setattr(autorange, "coarse_disparity", _fake_coarse(coarse, scale))
    assert find_search_range(None, None, geometry, limits).search.accept_px == (17.0, 63.0)


def _shaded_pair(disparity_px: int = 100, size=(640, 480)):
    """A fronto-parallel scene at ``disparity_px``: a textured band (columns 180-330) on a
    surface of 1 % contrast, both views darkened by the same vignetting at the same pixel
    coordinates (1 - 0.6 r², r = 1 at the corners) and given their own sensor noise."""
    width, height = size
    rng = np.random.default_rng(3)
    texture = cv2.GaussianBlur(rng.random((height, width + disparity_px)).astype(np.float32),
                               (0, 0), 2.0)
    texture = (texture - texture.mean()) / texture.std()
    contrast = np.full(texture.shape, 0.01, np.float32)
    contrast[:, 180:330] = 0.3
    scene = 0.6 + contrast * texture
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = ((xx - width / 2) ** 2 + (yy - height / 2) ** 2) / ((width / 2) ** 2 + (height / 2) ** 2)
    vignetting = 1.0 - 0.6 * r2

    def to12(view):
        noisy = view * vignetting + rng.normal(0.0, 0.003, view.shape)
        return np.clip(np.round(noisy * 3000 + 200), 0, 4095).astype(np.uint16)

    # the left pixel x sees the scene point x, the right pixel x the point x + disparity
    return to12(scene[:, :width]), to12(scene[:, disparity_px:disparity_px + width])


@pytest.mark.xfail(strict=True, reason="known limit: shading common to both views that the "
                   "calibration does not describe matches at d ~ 0 on the weakly textured "
                   "surface and the band reaches down to 0; no method-derived coarse filter "
                   "evaluated removes it without costing another scene its ground truth's range "
                   "(docs/pipeline.md)")
def test_common_vignetting_does_not_pull_the_band_down_to_zero():
    left, right = _shaded_pair(100)
    found = find_search_range(left, right, rectified_geometry(_cal()), {})
    low, high = found.search.accept_px
    assert low <= 100.0 <= high
    assert low > 50.0  # the scene is at 100 px: nothing in it lies near infinity
