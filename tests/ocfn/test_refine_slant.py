"""Sub-pixel refinement on steep slants: the plane in every pass, the foreshortened gradient and
the stretched start for 0.5 px/px along x (:mod:`ocfn.refine.slant_start`)."""

from __future__ import annotations

import numpy as np
import pytest

from ocfn.refine import RefineParams, refine_disparity
from ocfn.refine.slant_start import match_cost, refine_with_slant_start, stretched_start
from ocfn.stereo import DisparityRange, compute_disparity
from tests.helpers.textures import render_surface

H, W = 100, 200


def render_plane(slope, axis, rng, *, noise=1.0):
    """12-bit pair of a plane ``d_L = 40 + slope (x - 120)`` (or ``(y - 50)``), exact: the right
    pixel ``x_r`` sees the point ``x_l = x_r + d_L(x_l)`` of a sum of cosines. Returns the views,
    the truth on the left grid and SGBM's search range."""
    def plane(x, y):
        return 40.0 + slope * ((x - 120) if axis == "x" else (y - 50))

    left, right, truth = render_surface(H, W, plane, rng, noise=noise)
    lo = max(int(np.floor(truth.min())) - 4, 0)
    search = DisparityRange(lo, 16 * int(np.ceil((truth.max() + 5 - lo) / 16)))
    return left, right, truth, search


def interior(truth, search):
    """Pixels whose match lies in the right view, off SGBM's blind band and the borders."""
    xs = np.arange(W)[None, :]
    core = (xs - truth >= 12) & (xs >= search.min_disparity + search.num_disparities)
    core &= xs < W - 12
    core[:12] = core[-12:] = False
    return core


def stats(refined, truth, core):
    err = (refined - truth)[core]
    return float(np.nanmean(err)), float(np.sqrt(np.nanmean(err ** 2))), float(
        np.isfinite(err).mean())


# The mean error of one 100 x 200 view has a standard error of ~0.005-0.009 px (per-pixel RMS
# 0.05-0.1 px over ~100 independent 9 x 9 windows): the bounds here are a few of those; the
# bias itself (<= 0.003 px over many planes) is measured in benchmarks/subpixel_bias.py.


@pytest.mark.parametrize(("slope", "axis"), [(0.3, "x"), (0.5, "y")])
def test_slanted_plane_refined_from_sgbm(rng, slope, axis):
    left, right, truth, search = render_plane(slope, axis, rng)
    sgbm = compute_disparity(left, right, search)
    core = interior(truth, search)
    mean, rms, density = stats(refine_disparity(left, right, sgbm), truth, core)
    assert density > 0.9
    assert abs(mean) < 0.02
    assert rms < 0.12


def test_more_passes_do_not_degrade_a_slant(rng):
    # Every pass fits the window's plane: a constant fit on a 0.5 px/px slant along y is off
    # by the slope times the weights' centroid, and passes of it drifted away from the truth.
    left, right, truth, search = render_plane(0.5, "y", rng)
    start = (truth + 0.1 * rng.standard_normal(truth.shape)).astype(np.float32)
    core = interior(truth, search)
    _, rms2, dens2 = stats(refine_disparity(left, right, start), truth, core)
    _, rms6, dens6 = stats(refine_disparity(left, right, start, RefineParams(iterations=6)),
                           truth, core)
    assert rms6 < 1.1 * rms2
    assert dens6 > dens2 - 0.01
    assert rms2 < 0.1


def test_steep_slant_along_x_needs_the_stretched_start(rng):
    # 0.5 px/px along x: the right view is foreshortened 2:1 and SGBM's start fails (the
    # refinement from it answers almost nowhere); SGBM on the right view stretched by 2 along x
    # gives a start the refinement takes to the plane.
    left, right, truth, search = render_plane(0.5, "x", rng)
    sgbm = compute_disparity(left, right, search)
    core = interior(truth, search)
    _, _, plain_density = stats(refine_disparity(left, right, sgbm), truth, core)
    assert plain_density < 0.1
    start = stretched_start(left, right, search)
    assert np.mean(np.abs(start - truth)[core] < 0.5) > 0.95
    mean, rms, density = stats(refine_with_slant_start(left, right, sgbm, search), truth, core)
    assert density > 0.95
    assert abs(mean) < 0.02
    assert rms < 0.15


def test_stretched_start_keeps_sgbm_answers_on_a_fronto_parallel_plane(rng):
    # Where SGBM's start is refined, the stretched start gives the same minimum: SGBM's answer
    # is kept, bit for bit.
    left, right, truth, search = render_plane(0.0, "x", rng)
    sgbm = compute_disparity(left, right, search)
    plain = refine_disparity(left, right, sgbm)
    both = refine_with_slant_start(left, right, sgbm, search)
    core = interior(truth, search)
    same = np.isfinite(plain) & np.isfinite(both)
    assert same[core].mean() > 0.97
    np.testing.assert_array_equal(both[same], plain[same])


def test_match_cost_is_least_at_the_true_disparity(rng):
    from ocfn.refine import prefilter

    left, right, truth, _ = render_plane(0.2, "x", rng)
    L, R = prefilter(left), prefilter(right)
    d = truth.astype(np.float32)
    right_cost = match_cost(L, R, d, 9)
    wrong_cost = match_cost(L, R, d + 1.0, 9)
    rows, cols = slice(12, -12), slice(60, -12)
    assert np.median(right_cost[rows, cols]) < 0.1 * np.median(wrong_cost[rows, cols])
    holes = d.copy()
    holes[50, 100] = np.nan
    assert np.isinf(match_cost(L, R, holes, 9)[50, 100])


def test_stretched_start_validates_its_arguments():
    views = np.zeros((2, 40, 60), np.uint16)
    with pytest.raises(ValueError, match="stretch"):
        stretched_start(*views, DisparityRange(0, 16), stretch=0.5)
    with pytest.raises(ValueError, match="tile"):
        stretched_start(*views, DisparityRange(0, 16), tile=8)
