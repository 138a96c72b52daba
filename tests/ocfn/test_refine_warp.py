"""The refinement on slants: the pre-filter that follows the warp, and the plane where the first
pass's estimates slope (``RefineParams.warp_step``, ``plane_slope``)."""

from __future__ import annotations

import numpy as np
import pytest

from ocfn import bspline
from ocfn.refine import RefineParams, refine_disparity
from ocfn.refine.prefilter import prefilter, warped_kernels, warped_prefilter
from ocfn.stereo import compute_disparity
from tests.ocfn.test_refine_slant import interior, render_plane, stats

ALIKE = RefineParams(warp_step=None)


def test_warped_prefilter_at_zero_slope_is_the_prefilter(rng):
    image = (rng.random((80, 120)) * 4000).astype(np.float32)
    np.testing.assert_allclose(warped_prefilter(image, 0.0, 0.0), prefilter(image), atol=0.01)
    np.testing.assert_allclose(warped_prefilter(image, 0.0, 0.0, normalise=True),
                               prefilter(image, normalise=True), atol=1e-4)
    gauss, box = warped_kernels(0.3, -0.2)
    assert gauss is not None and box is not None
    assert gauss.sum() == pytest.approx(1.0, abs=1e-5) and box.sum() == pytest.approx(1.0, abs=1e-5)
    with pytest.raises(ValueError, match="slope_x must be below 1"):
        warped_kernels(1.0, 0.0)


@pytest.mark.parametrize(("slope", "axis"), [(0.3, "x"), (0.5, "y")])
def test_warped_right_view_matches_the_left_at_the_truth(rng, slope, axis):
    # the exact right view of a slanted plane, resampled at x - d with the true d: filtered
    # with the warped kernels it agrees with the filtered left view far better than filtered alike
    left, right, truth, search = render_plane(slope, axis, rng, noise=0.0)
    core = interior(truth, search)
    L = prefilter(left)
    ys, xs = np.mgrid[:truth.shape[0], :truth.shape[1]].astype(np.float32)
    at = xs - truth
    n = np.floor(at).astype(np.float32)
    f = (at - n).astype(np.float32)
    gx, gy = (slope, 0.0) if axis == "x" else (0.0, slope)
    residual = {}
    for name, view in (("alike", prefilter(right)), ("warped", warped_prefilter(right, gx, gy))):
        value, _ = bspline.evaluate(bspline.coefficients(view), n, f, ys)
        residual[name] = float(np.sqrt(np.mean((L - value)[core] ** 2)))
    assert residual["warped"] < 0.1 * residual["alike"], residual


@pytest.mark.parametrize(("slope", "axis"), [(0.3, "x"), (0.3, "y"), (0.5, "y")])
def test_slanted_plane_refined_on_warped_views(rng, slope, axis):
    left, right, truth, search = render_plane(slope, axis, rng)
    sgbm = compute_disparity(left, right, search)
    core = interior(truth, search)
    mean, rms, density = stats(refine_disparity(left, right, sgbm), truth, core)
    _, rms_alike, _ = stats(refine_disparity(left, right, sgbm, ALIKE), truth, core)
    assert density > 0.9
    assert abs(mean) < 0.01
    assert rms < 0.3 * rms_alike, (rms, rms_alike)


def test_plane_at_the_edge_of_the_start_on_a_gentle_slope(rng):
    # 0.1 px/px along x: the start's spread sits at plane_spread, and next to SGBM's blind band
    # the window's valid pixels lie to one side; a constant fit there is off by the slope times
    # that offset (~ +0.1 px). The first pass's slope gives those windows the plane.
    left, right, truth, search = render_plane(0.1, "x", rng)
    sgbm = compute_disparity(left, right, search)
    first = search.min_disparity + search.num_disparities  # the first column SGBM answers
    rows = slice(12, -12)
    near = np.zeros(truth.shape, bool)
    near[rows, first:first + 3] = True
    errors = {}
    for name, params in (("default", RefineParams()), ("spread only", RefineParams(
            plane_slope=None))):
        err = (refine_disparity(left, right, sgbm, params) - truth)[near]
        errors[name] = float(np.nanmean(err))
    assert abs(errors["default"]) < 0.02, errors
    assert errors["spread only"] > 0.08, errors


def test_fronto_parallel_plane_is_refined_as_before(rng):
    # no slope to follow: no plane added, no warped view; the result is the spread rule's
    left, right, truth, search = render_plane(0.0, "x", rng)
    sgbm = compute_disparity(left, right, search)
    np.testing.assert_array_equal(
        refine_disparity(left, right, sgbm),
        refine_disparity(left, right, sgbm, RefineParams(plane_slope=None, warp_step=None)))
