"""Tests of the plane fits, region grids and planar segmentation (``ocfn.measure``)."""

from __future__ import annotations

import numpy as np
import pytest

from ocfn.errors import FrameError
from ocfn.measure import PlaneFit, fit_plane, grid_planes, region_grid, segment_planes

F_PX = 1500.0
P1 = np.array([[F_PX, 0, 160.0, 0], [0, F_PX, 120.0, 0], [0, 0, 1, 0]])


def _plane_depth(c0, c1, c2, shape=(240, 320)):
    """Exact depth of the plane Z = c0 + c1·X + c2·Y seen through P1."""
    vv, uu = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    xn, yn = (uu - P1[0, 2]) / F_PX, (vv - P1[1, 2]) / F_PX
    return (c0 / (1.0 - c1 * xn - c2 * yn)).astype(np.float32)


def test_fit_recovers_a_tilted_plane_exactly():
    c1, c2 = np.tan(np.radians(5.0)), np.tan(np.radians(-3.0))
    depth = _plane_depth(250.0, c1, c2)
    fit = fit_plane(depth, (40, 30, 200, 150), P1=P1)
    assert isinstance(fit, PlaneFit)
    assert fit.tilt_x_deg == pytest.approx(5.0, abs=1e-3)
    assert fit.tilt_y_deg == pytest.approx(-3.0, abs=1e-3)
    assert fit.center_px == pytest.approx((139.5, 104.5))
    assert fit.center_depth_mm == pytest.approx(float(depth[104, 139]), abs=0.01)
    assert fit.rms_um < 5.0 and fit.ptv_um < 20.0  # float32 depth rounding only
    assert fit.n_px == 200 * 150
    assert np.linalg.norm(fit.normal) == pytest.approx(1.0)
    assert fit.residual_um.dtype == np.float32 and fit.residual_um.shape == depth.shape
    assert np.isnan(fit.residual_um[0, 0]) and np.isfinite(fit.residual_um[50, 50])
    assert set(fit.to_dict()) >= {"center_depth_mm", "tilt_x_deg", "rms_um", "ptv_um", "n_px"}


def test_rms_and_flatness_of_a_known_bump(rng):
    depth = _plane_depth(220.0, 0.0, 0.0)
    noise = rng.normal(0.0, 0.010, depth.shape).astype(np.float32)  # 10 µm
    fit = fit_plane(depth + noise, np.ones(depth.shape, bool), P1=P1)
    assert fit.center_depth_mm == pytest.approx(220.0, abs=1e-3)
    assert fit.rms_um == pytest.approx(10.0, rel=0.05)
    bumped = depth.copy()
    bumped[100:110, 100:110] += 0.050  # a 50 µm step
    assert fit_plane(bumped, np.ones(depth.shape, bool), P1=P1).ptv_um == pytest.approx(50, abs=1)


def test_robust_fit_ignores_outliers(rng):
    depth = _plane_depth(230.0, 0.02, 0.0) + rng.normal(0, 0.005, (240, 320)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.1] += 5.0
    depth[:5, :5] = np.nan
    plain = fit_plane(depth, (0, 0, 320, 240), P1=P1)
    robust = fit_plane(depth, (0, 0, 320, 240), P1=P1, robust=True)
    truth = float(_plane_depth(230.0, 0.02, 0.0)[120, 160])
    assert abs(robust.center_depth_mm - truth) < 0.002
    assert abs(plain.center_depth_mm - truth) > 0.3
    assert robust.rms_um < 8.0 and robust.n_px < 0.95 * (320 * 240 - 25)
    assert np.isnan(robust.residual_um[:5, :5]).all()


def test_region_grid_and_grid_planes():
    tiles = region_grid((10, 20, 100, 60), 3, 4)
    assert len(tiles) == 12 and tiles[0] == (10, 20, 25, 20)
    assert sum(w * h for *_, w, h in tiles) == 100 * 60
    assert tiles[-1][0] + tiles[-1][2] == 110 and tiles[-1][1] + tiles[-1][3] == 80
    planes = grid_planes(_plane_depth(240.0, 0, 0), (0, 0, 320, 240), 2, 2, P1=P1)
    assert list(planes) == ["r0c0", "r0c1", "r1c0", "r1c1"]
    assert all(abs(fit.center_depth_mm - 240.0) < 1e-3 for _, fit in planes.values())


def test_bad_regions_are_refused():
    depth = _plane_depth(240.0, 0, 0)
    with pytest.raises(FrameError, match="outside the 320×240 px map"):
        fit_plane(depth, (300, 0, 50, 10), P1=P1)
    with pytest.raises(FrameError, match="mask has shape"):
        fit_plane(depth, np.ones((10, 10), bool), P1=P1)
    with pytest.raises(FrameError, match="bool mask or an"):
        fit_plane(depth, "centre", P1=P1)
    with pytest.raises(FrameError, match="at least 3"):
        fit_plane(np.full_like(depth, np.nan), (0, 0, 10, 10), P1=P1)
    with pytest.raises(FrameError, match="P1 must be"):
        fit_plane(depth, (0, 0, 10, 10), P1=np.eye(3))
    with pytest.raises(FrameError, match="2-D"):
        fit_plane(depth[None], (0, 0, 10, 10), P1=P1)
    with pytest.raises(FrameError, match="cannot hold"):
        region_grid((0, 0, 3, 3), 4, 1)
    with pytest.raises(FrameError, match="empty"):
        region_grid((0, 0, 0, 3), 1, 1)
    with pytest.raises(FrameError, match="integers"):
        region_grid((0, 0, 9, 9), 1.5, 1)


def _cards(rng):
    """Six overlapping cards 10 mm apart (220–270 mm) in front of a background at 320 mm."""
    depth = np.full((240, 320), 320.0, dtype=np.float32)
    truth = {}
    for i, nominal in enumerate(range(270, 210, -10)):  # far cards first, nearer ones on top
        left, top = 20 + 40 * (5 - i), 20 + 12 * (5 - i)
        depth[top : top + 110, left : left + 80] = nominal
        truth[nominal] = (left, top)
    depth += rng.normal(0.0, 0.05, depth.shape).astype(np.float32)
    depth[rng.random(depth.shape) < 0.02] = np.nan
    return depth, truth


def test_segmentation_finds_six_overlapping_cards_and_the_background(rng):
    depth, _ = _cards(rng)
    regions = segment_planes(depth, P1=P1, min_px=500)
    sizes = [r.n_px for r in regions]
    assert sizes == sorted(sizes, reverse=True)
    assert regions[0].fit.center_depth_mm == pytest.approx(320.0, abs=0.05)  # the background
    card_depths = sorted(round(r.fit.center_depth_mm) for r in regions[1:])
    assert card_depths == [220, 230, 240, 250, 260, 270]
    for region in regions[1:]:
        assert abs(region.fit.center_depth_mm - round(region.fit.center_depth_mm)) < 0.05
        assert region.fit.rms_um < 80.0
        x, y, w, h = region.bbox
        assert region.mask[y : y + h, x : x + w].sum() == region.n_px


def test_segmentation_is_deterministic_and_validates(rng):
    depth, _ = _cards(rng)
    first = segment_planes(depth, P1=P1, min_px=500, seed=3)
    second = segment_planes(depth, P1=P1, min_px=500, seed=3)
    assert [r.bbox for r in first] == [r.bbox for r in second]
    with pytest.raises(FrameError, match="tolerance_mm"):
        segment_planes(depth, P1=P1, tolerance_mm=0)
    with pytest.raises(FrameError, match="min_px"):
        segment_planes(depth, P1=P1, min_px=1)
    with pytest.raises(FrameError, match="max_tilt_deg"):
        segment_planes(depth, P1=P1, max_tilt_deg=0)


def test_segmentation_on_a_strided_grid_matches_full_resolution(rng):
    depth, _ = _cards(rng)
    full = segment_planes(depth, P1=P1, min_px=500, work_px=depth.size)
    strided = segment_planes(depth, P1=P1, min_px=500, work_px=depth.size // 9)
    assert len(full) == len(strided) == 7
    by_depth = lambda regions: sorted(regions, key=lambda r: r.fit.center_depth_mm)  # noqa: E731
    for a, b in zip(by_depth(full), by_depth(strided), strict=True):
        assert abs(a.fit.center_depth_mm - b.fit.center_depth_mm) < 0.02
        assert abs(a.n_px - b.n_px) < 0.05 * a.n_px
