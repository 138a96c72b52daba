"""Unbiased sub-pixel disparity: Lucas-Kanade with a first-order (affine) window and an exact
cubic B-spline.

SGBM's sub-pixel step fits a parabola through three matching costs. That estimate is biased
toward whole pixels ("pixel locking", up to ~0.25 px on a blurred random texture); on a
fronto-parallel target every pixel shares the same fractional disparity and so the same bias,
which region averaging cannot remove. A 30 µm stage step at 212.5 mm is ~0.011 px.

:func:`refine_disparity` starts from the SGBM disparity and, per pixel, minimises the squared
difference between the left view and the right view resampled at ``x - d`` over a window. Each
window pixel ``x'`` is linearised around its own current disparity ``d(x')``, which gives it a
target ``d(x') - r / g`` of weight ``g²``,

    r = L(x') - R(x' - d(x')),   g = (L'(x') + R'(x' - d(x'))) / 2,

and the window fits these targets with a **first-order shape function**,
``d(x + u, y + v) = p0 + p1 u + p2 v`` (weighted least squares, a 3×3 system per pixel whose
entries are window moments ``sum_W g² {1, u, v, u², uv, v²}`` and ``sum_W (g² d - g r) {1, u,
v}``: separable filters, ``cv2.sepFilter2D``). The pixel's new disparity is the plane at its
centre, ``p0``; ``p1``, ``p2`` are the local gradients ``∂d/∂x``, ``∂d/∂y``. This is the
inverse-compositional Gauss-Newton of digital image correlation with affine subset shape
functions, in its dense form: a slanted or gently curved surface is refined, not rejected. The
plane gives the centre value, in every Gauss-Newton pass, where the window's start disparities
spread about their mean by more than ``plane_spread`` (elsewhere the constant fit does: on a
fronto-parallel textured plane the two extra unknowns only add texture-correlated error; on a
slant the constant fit is off by the slope times the weights' centroid), and after the first
pass also where the first pass's estimates slope by more than ``plane_slope``; ``model="constant"``
is the zero-order window of earlier versions everywhere. On a slant along x the right view is
foreshortened (``R'(x - d) = L'(x) / (1 - ∂d/∂x)`` at the match): where the plane is fitted,
the next pass's symmetric gradient takes the left view's gradient times ``1 / (1 - ∂d/∂x)``.
Beyond ~0.4 px/px along x SGBM itself no longer matches; :mod:`~ocfn.refine.slant_start` gives
a start there (SGBM on a right view stretched along x). A window whose texture cannot fix a
slope (all in one row or column: a near-singular system) falls back to the constant fit.

Three choices keep it unbiased, each measured in ``benchmarks/subpixel_bias.py``:

* **Exact interpolation** with the cubic B-spline of :mod:`ocfn.bspline` (``cv2.remap``
  quantises positions to 1/32 px, up to ~0.03 px of bias; Keys' cubic convolution ~0.01 px).
* **The same pre-filter on both views**: a light Gaussian blur (sigma 1 px) that removes the
  frequencies interpolation handles worst and makes noise bias small, then subtraction of a local
  mean (15 px box) so a gain/offset difference between the two lenses does not bias the fit.
  On a slant the right view's kernels follow the warp between the views (a filter applied
  alike does not commute with it): after the first pass, pixels whose slope (binned to
  ``warp_step``) reaches ``warp_from`` are refined on a right view pre-filtered with their
  bin's warped kernels (:func:`~ocfn.refine.prefilter.warped_prefilter`).
* **Left-anchored, one-sided warping**: the left view is never resampled, so each disparity
  belongs to its own left pixel even on steep slopes.

Depth edges. A window whose start disparities do not fit one plane (their residual from the
best plane has a standard deviation above ``max_spread``) straddles a depth edge: it is not
refined and does not pull its neighbours. Such a pixel then takes the plane of a neighbouring
window *shifted to one side* (centred half a window to the left, right, above or below, whose
window still holds the pixel): of those that refined cleanly, the one whose own start
disparities fit a plane best, and only where that plane agrees with the pixel's own start
within ``max_change`` (a window on the other side of the edge does not). Rejection is left for
pixels where nothing fits: no clean window holds them, the estimate moves by more than
``max_change`` px, the window has no texture or the match leaves the right view. Those keep
NaN (``on_reject="nan"``, the default), keep their SGBM value (``"start"``: except where the
pixel matches nothing or its match leaves the view) or keep it everywhere (``"keep"``);
:func:`refine_with_mask` returns which pixels hold the refinement's own estimate. Pixels
without an SGBM disparity stay NaN (the left-right mask is kept). :func:`second_look` refines
the pixels left unrefined once more on the views without the pre-blur (``second_look``, off by
default): answers for the depth map, not measurements.

Occlusions. A pixel whose 3×3 neighbourhood leaves residuals far above the image's noise
(Tukey weights, ``robust``) matches nothing: visible in one view only, or its window mixes two
surfaces. It is rejected, and a pixel given a shifted window's plane must match there itself.

The package, by concept: :mod:`~ocfn.refine.params` (the settings),
:mod:`~ocfn.refine.prefilter` (the views' pre-filter), :mod:`~ocfn.refine.moments` (window
moments and the plane solve), :mod:`~ocfn.refine.edges` (the start's spread and the shifted
windows), :mod:`~ocfn.refine.driver` (:func:`refine_disparity`, one run's state and steps) and
:mod:`~ocfn.refine.slant_start` (a start for steep slants along x);
the spline is :mod:`ocfn.bspline`, the strip pool :mod:`ocfn.pool`.
"""

from __future__ import annotations

from ocfn.refine.driver import refine_disparity, refine_with_mask, second_look
from ocfn.refine.params import ON_REJECT, RefineParams
from ocfn.refine.prefilter import prefilter, prefilter_pair

__all__ = ["ON_REJECT", "RefineParams", "prefilter", "prefilter_pair", "refine_disparity",
           "refine_with_mask", "second_look"]
