"""The rim-plane fill: a hole in one plane takes that plane; any other hole keeps the prior."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ocfn.fusion import fuse
from ocfn.planefill import rim_plane_fill

SIZE = 240
SIGMA_MM = 0.1


def _inclined(rng: np.random.Generator, *, noise_mm: float = SIGMA_MM) -> np.ndarray:
    """A plane inclined along x and y (1/Z affine in the pixel coordinates), 230-250 mm, with
    spatially correlated noise (white noise blurred over 1.5 px, rescaled to ``noise_mm``)."""
    y, x = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    inverse = 1.0 / 230.0 + (1.0 / 250.0 - 1.0 / 230.0) * (0.7 * x + 0.3 * y) / SIZE
    noise = cv2.GaussianBlur(rng.normal(0.0, 1.0, (SIZE, SIZE)), (0, 0), 1.5)
    return (1.0 / inverse + noise * noise_mm / noise.std()).astype(np.float32)


def _truth() -> np.ndarray:
    return _inclined(np.random.default_rng(0), noise_mm=0.0)


def _with_hole(depth: np.ndarray, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
    out = depth.copy()
    out[y0:y1, x0:x1] = np.nan
    return out


def test_a_hole_in_one_plane_takes_that_plane():
    stereo = _with_hole(_inclined(np.random.default_rng(1)), 80, 150, 90, 170)
    fill = rim_plane_fill(stereo)
    hole = ~np.isfinite(stereo)
    assert fill.holes == 1 and fill.filled == 1
    assert np.isfinite(fill.depth[hole]).all() and not np.isfinite(fill.depth[~hole]).any()
    error = fill.depth[hole] - _truth()[hole]
    # the rim's ~1900 px of 0.1 mm noise, correlated over ~28 px (n_eff ≈ 70), fix the plane's
    # level to about 0.1/√70 = 0.012 mm; its tilt errs most at the hole's far corners
    assert abs(float(np.mean(error))) < 0.04 and float(np.abs(error).max()) < 0.12
    assert fill.fraction == pytest.approx(hole.mean())


def test_a_rim_across_two_surfaces_is_not_filled():
    stereo = _inclined(np.random.default_rng(2))
    stereo[:, 130:] += 5.0  # an occluding edge through the hole: two surfaces 5 mm apart
    stereo = _with_hole(stereo, 80, 150, 90, 170)
    assert rim_plane_fill(stereo).filled == 0


def test_a_curved_rim_is_not_filled():
    y, x = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    bowl = 240.0 + 2.0e-4 * ((x - 120.0) ** 2 + (y - 115.0) ** 2)  # 2.5 mm deep over the hole
    noise = np.random.default_rng(3).normal(0.0, SIGMA_MM, bowl.shape)
    stereo = _with_hole((bowl + noise).astype(np.float32), 60, 170, 60, 180)
    assert rim_plane_fill(stereo).filled == 0


def test_a_hole_seen_from_one_side_is_not_extrapolated():
    # open to the top, left and bottom borders: its rim lies only to its right
    stereo = _with_hole(_inclined(np.random.default_rng(4)), 0, SIZE, 0, 90)
    assert rim_plane_fill(stereo).filled == 0


def test_small_holes_are_left_to_the_interpolation():
    stereo = _with_hole(_inclined(np.random.default_rng(5)), 100, 110, 100, 110)  # 100 px
    fill = rim_plane_fill(stereo, min_area_px=200)
    assert fill.holes == 0 and not np.isfinite(fill.depth).any()


def test_the_stereo_next_to_the_hole_is_not_used_inside_the_inner_band():
    stereo = _with_hole(_inclined(np.random.default_rng(6)), 80, 150, 90, 170)
    hole = ~np.isfinite(stereo)
    near = cv2.distanceTransform((~hole).astype(np.uint8), cv2.DIST_L2, 3) <= 5
    stereo[near & ~hole] += 0.5  # the stereo at the hole's edge pulled 0.5 mm far
    pulled = rim_plane_fill(stereo).depth[hole] - _truth()[hole]
    clean = rim_plane_fill(stereo, inner_px=6).depth[hole] - _truth()[hole]
    assert float(np.mean(pulled)) > 0.4
    assert abs(float(np.mean(clean))) < 0.04


def test_fuse_fills_the_hole_with_the_plane_only_when_asked():
    stereo = _with_hole(_inclined(np.random.default_rng(7)), 80, 150, 90, 170)
    hole = ~np.isfinite(stereo)
    prior = np.full(stereo.shape, 1.0, np.float32)
    prior[np.isfinite(stereo)] = stereo[np.isfinite(stereo)]  # agrees with stereo, flat in the hole
    off = fuse(prior, stereo)
    on = fuse(prior, stereo, plane_fill=True)
    assert off.plane_filled_fraction == 0.0 and "plane_fill" not in off.timings_s
    assert on.plane_filled_fraction == pytest.approx(hole.mean())
    # far from the hole's edge eq. 8 uses D_scaled alone: the plane there, the prior without
    inner = cv2.erode(hole.astype(np.uint8), np.ones((11, 11), np.uint8)).astype(bool)
    assert np.abs(on.depth[inner] - _truth()[inner]).max() < 0.05
    assert np.abs(off.depth[inner] - _truth()[inner]).max() > 1.0
    np.testing.assert_array_equal(on.depth[~hole], off.depth[~hole])


def test_group_medians_are_numpys_medians():
    from ocfn.planefill import _group_medians

    rng = np.random.default_rng(4)
    groups = rng.integers(0, 9, 501)
    values = rng.normal(0.0, 1.0, 501)
    ids, sizes, medians, index = _group_medians(groups, values)
    for k, g in enumerate(ids):
        assert sizes[k] == np.count_nonzero(groups == g)
        assert medians[k] == np.median(values[groups == g])  # exactly: odd and even sizes
    assert np.array_equal(ids[index], groups)
