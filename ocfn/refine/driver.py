"""The refinement's driver: :func:`refine_disparity` and the named state of one run.

A run (:class:`_Refinement`) holds the pre-filtered views, the start disparities and the
per-pixel buffers; its steps each fill the buffers on one strip of rows (``_STRIP`` rows, on
the shared pool of :mod:`ocfn.pool`): the spline of the right view (``splines``), the start's
spread (``spread_of``), then per Gauss-Newton pass the per-pixel terms (``terms``), the robust
weights (``weigh``) and the window fit (``update``), and last the acceptance tests
(``finish``) and the shifted windows at depth edges (``shifted``).
"""

from __future__ import annotations

import dataclasses
import logging
import time

import cv2
import numpy as np

from ocfn import bspline
from ocfn.errors import FrameError
from ocfn.image import grey
from ocfn.pool import halo, scratch, shared_pool, strips
from ocfn.refine.edges import (
    coarse_slopes,
    evaluate_at,
    plane_needed,
    shifted_windows,
    start_spread,
    upsample,
)
from ocfn.refine.moments import WindowMoments, compact_plane, solve_plane, window_sum
from ocfn.refine.params import RefineParams
from ocfn.refine.prefilter import prepare, warped_kernels, warped_prefilter

__all__ = ["refine_disparity", "refine_with_mask", "second_look"]

log = logging.getLogger(__name__)

_STRIP = 64  # rows per work item: a strip's temporaries stay in cache
_TUKEY_FLOOR = 0.25  # least Tukey constant, as a fraction of the pre-filtered view's RMS
_OCCLUDED = 0.25  # least mean Tukey weight of a 3x3 neighbourhood that matches something
_COMPACT = True  # the affine model's plane only where it is used (False: on every pixel)
_DERIV = np.array([[-0.5, 0, 0.5]], np.float32)  # (c[n+1] - c[n-1]) / 2
_MAX_SLOPE = 0.8  # the largest |∂d/∂x| the symmetric gradient's stretch follows, px/px
_DEFAULTS = RefineParams()
# the first pass's slopes: fitted over 3 windows on 3 × 3 px block means, where the fit's
# residual (std) is at most 0.25 px (a depth edge in the window tilts the plane and leaves more)
_SLOPE_BLOCK = 3
_SLOPE_FIT_PX = 0.25


class _Refinement:
    """One run of :func:`refine_disparity`: its inputs, buffers and steps (module docstring)."""

    def __init__(self, L: np.ndarray, R: np.ndarray, disparity: np.ndarray,
                 params: RefineParams, raw_right: np.ndarray | None = None) -> None:
        h, w = L.shape
        self.L, self.R, self.disparity, self.params = L, R, disparity, params
        # the right view before its pre-filter, for the pre-filters that follow a slant
        self.raw_right = raw_right
        self.h, self.w = h, w
        self.valid = np.isfinite(disparity)
        self.pool = shared_pool()
        self.strips = strips(h, _STRIP)
        self.indices = range(len(self.strips))
        self.half = params.window // 2
        self.affine = params.model == "affine"
        self.moments = WindowMoments(params.window)
        # the right view's spline, the left view's gradient, the start and the estimate
        self.coeffs = [np.empty((h, w), np.float32) for _ in range(4)]
        self.grad_l = np.empty((h, w), np.float32)
        self.grad_l2 = np.empty((h, w), np.float32)
        self.d0 = np.empty((h, w), np.float32)
        self.d = np.empty((h, w), np.float32)
        self.mean = np.float32(0)
        # the start's spread (max_spread): which pixels are refined, which need a plane
        self.active = self.valid
        self.spread: np.ndarray | None = None
        self.planar: np.ndarray | None = None
        self.edge: np.ndarray | None = None
        self.needed: np.ndarray | None = None
        self.ref_level = 0.0
        # the terms of one pass, its robust weights and the accepted pixels
        self.inside = np.empty((h, w), bool)
        self.num = np.empty((h, w), np.float32)
        self.gg = np.empty((h, w), np.float32)
        self.ok = np.empty((h, w), bool)
        self.unmatched = np.zeros((h, w), bool)  # matches nothing here (occluded, off the view)
        self.slope_x = np.zeros((h, w), np.float32) if self.affine else None
        self.slope_y = np.zeros((h, w), np.float32) if self.affine else None
        # 1 / (1 - ∂d/∂x) on the pixels fitted with a plane (1 elsewhere): the left view's
        # gradient in the right view's pixels, for the symmetric gradient on a slant
        self.stretch = np.ones((h, w), np.float32) if self.affine else None
        self.stretched = [False] * len(self.strips)  # per strip: a stretch differs from 1
        self.resid = np.zeros((h, w), np.float32)
        self.weight = np.ones((h, w), np.float32)
        self.scale = 0.0
        self.signal = 0.0
        self.threshold = 0.0
        self.busy: list[bool] = []
        self.sloped: list[bool] = []  # per strip: a refined window there needs a plane
        # slope bins (warp_step): per pixel the bin whose warped pre-filter its residual uses
        # (-1: the right view pre-filtered alike), per bin its rows and spline coefficients
        self.bin: np.ndarray | None = None
        # per bin: its first row, the right view's first column its spline holds, the left
        # columns its pixels span and the spline's coefficients
        self.warped: list[tuple[int, int, int, int, list[np.ndarray]]] = []
        self.strip_bins: list[list[int]] = [[] for _ in self.strips]
        self.xs1 = np.arange(-1, w - 1, dtype=np.float32)[None, :]
        self.ys = bspline.row_coordinates(h, w)

    def span(self, index: int) -> tuple[int, int, int, int]:
        """Strip ``index`` widened by half a window (:func:`ocfn.pool.halo`)."""
        return halo(self.strips[index], self.h, self.half)

    def box(self, image: np.ndarray, normalize: bool = False, tag: str = "box") -> np.ndarray:
        return window_sum(image, self.params.window, tag, normalize)

    # -- set-up -----------------------------------------------------------------------------

    def start(self) -> None:
        """Splines, the start's spread and where the last pass needs a plane."""
        params, valid, h, w = self.params, self.valid, self.h, self.w
        jobs = [self.pool.submit(self.splines, index) for index in self.indices]
        self.mean = np.float32(self.disparity[valid].mean())  # as d0[valid], meanwhile
        for job in jobs:
            job.result()
        if params.max_spread is not None:
            self.active = np.empty((h, w), bool)
            self.spread = np.empty((h, w), np.float32)
            self.planar = np.zeros((h, w), bool)
            self.edge = np.empty((h, w), bool) if self.affine else None
            jobs = [self.pool.submit(self.spread_of, index) for index in self.indices]
        self.ref_level = float(np.mean(self.grad_l[valid] ** 2))  # meanwhile
        for job in jobs:
            job.result()
        self.busy = [bool(self.active[r0:r1].any()) for r0, r1 in self.strips]
        self.plan_planes()
        self.signal = float(np.sqrt(np.mean(np.square(self.L[::3, ::3], dtype=np.float64))))

    def plan_planes(self) -> None:
        """Where the affine passes need the plane (``needed``, :func:`plane_needed`) and which
        strips hold a refined window with a plane (``sloped``), from ``planar`` and ``edge``."""
        planar, edge = self.planar, self.edge
        if not (self.affine and planar is not None):
            self.sloped = [True] * len(self.strips)
            return
        if edge is not None:
            needed = self.needed = np.empty((self.h, self.w), bool)
            list(self.pool.map(lambda rows: plane_needed(planar, edge, self.half, rows, needed),
                               self.strips))
        self.sloped = [bool((planar[r0:r1] & self.active[r0:r1]).any()) for r0, r1 in self.strips]

    def splines(self, index: int) -> None:
        # Every filter here runs along x only, so a strip of rows is exactly the whole image's
        # result on those rows; strips run on all cores (OpenCV's filters are single-threaded).
        r0, r1 = self.strips[index]
        bspline.coefficients_into(self.R[r0:r1], [a[r0:r1] for a in self.coeffs])
        smooth = bspline.prefiltered(self.L[r0:r1])
        # The left view's B-spline derivative at the pixel centres: (c[n+1] - c[n-1]) / 2.
        g = self.grad_l[r0:r1]
        cv2.filter2D(smooth, cv2.CV_32F, _DERIV, dst=g, borderType=cv2.BORDER_REFLECT)
        np.multiply(g, g, out=self.grad_l2[r0:r1])
        start = self.d0[r0:r1]
        start[...] = self.disparity[r0:r1]
        start[~self.valid[r0:r1]] = 0
        self.d[r0:r1] = start

    def spread_of(self, index: int) -> None:
        assert self.spread is not None and self.planar is not None
        a0, a1, o0, o1 = span = self.span(index)
        r0, r1 = self.strips[index]
        start_spread(self.moments, self.params, self.valid[a0:a1], self.d0[a0:a1], self.mean,
                     span, self.spread[r0:r1], self.active[r0:r1], self.planar[r0:r1],
                     None if self.edge is None else self.edge[r0:r1])

    # -- Gauss-Newton passes ----------------------------------------------------------------

    def terms(self, index: int) -> None:
        # Per-pixel terms of the update for one strip of rows (cache-sized; strips run on
        # all cores since NumPy and OpenCV release the GIL).
        r0, r1 = self.strips[index]
        if not self.busy[index]:  # no pixel to refine: the terms are zero (exactly as computed)
            self.inside[r0:r1] = False
            self.num[r0:r1] = 0
            self.gg[r0:r1] = 0
            return
        ds = self.d[r0:r1]
        shape = ds.shape
        # x - d = (x - 1 - floor(d)) + (1 - frac(d)): the integer tap n and the fraction f
        # in (0, 1], without forming x - d in float32 (which would round at ~1e-4 px).
        whole = np.floor(ds, out=scratch("t-f", shape))
        n = np.subtract(self.xs1, whole, out=scratch("t-n", shape))
        f = whole
        f += 1
        f -= ds
        ins = self.inside[r0:r1]
        np.greater_equal(n, 1, out=ins)
        ins &= n <= self.w - 3
        ins &= self.active[r0:r1]
        value, g2 = bspline.evaluate(self.coeffs, n, f, self.ys[r0:r1],
                                     out=[scratch(f"t-a{j}", shape) for j in range(5)])
        if self.strip_bins[index]:
            assert self.bin is not None
            for code in self.strip_bins[index]:
                lo, c0, x0, x1, coeffs = self.warped[code]
                part = (slice(None), slice(x0, x1))
                sub = (r1 - r0, x1 - x0)
                rows = np.subtract(self.ys[r0:r1, x0:x1], np.float32(lo), out=scratch("t-r", sub))
                taps = np.subtract(n[part], np.float32(c0), out=scratch("t-c", sub))
                v, g = bspline.evaluate(coeffs, taps, np.ascontiguousarray(f[part]), rows,
                                        out=[scratch(f"t-b{j}", sub) for j in range(5)])
                sel = np.equal(self.bin[r0:r1, x0:x1], code, out=scratch("t-sel", sub, bool))
                np.copyto(value[part], v, where=sel)
                np.copyto(g2[part], g, where=sel)
        # residual 2r = 2 (L - R(x - d)) and gradient g2 = L' / (1 - ∂d/∂x) + R'(x - d) = 2g:
        # on a slant along x the right view is foreshortened, R'(x - d) = L'(x) / (1 - ∂d/∂x)
        # at the match, and the plain mean L' + R' would under-estimate the Jacobian R'
        np.subtract(self.L[r0:r1], value, out=value)
        if self.stretch is not None and self.stretched[index]:
            g2 += np.multiply(self.grad_l[r0:r1], self.stretch[r0:r1], out=scratch("t-s", shape))
        else:
            g2 += self.grad_l[r0:r1]
        g2 *= ins
        np.abs(value, out=self.resid[r0:r1])
        # target weight g^2 and weight x target g^2 (d - mean) - g r, times 4
        np.multiply(g2, g2, out=self.gg[r0:r1])
        value *= g2
        value += value
        out = self.num[r0:r1]
        np.subtract(ds, self.mean, out=out)
        out *= self.gg[r0:r1]
        out -= value

    def weigh(self, index: int) -> None:
        # Robust (Tukey) weights of the pixels: a residual far above the image's noise is
        # another surface (a depth edge, an occlusion), not a match. They decide which pixels
        # match nothing; they do not weigh the fit (weights that depend on the residual make
        # the estimate depend on the fractional disparity: a resolution sweep's slope came
        # out 1.015 instead of 1.002 with them).
        r0, r1 = self.strips[index]
        if not self.busy[index]:
            return
        wt = self.weight[r0:r1]
        np.multiply(self.resid[r0:r1], 1 / self.scale, out=wt)
        np.multiply(wt, wt, out=wt)
        np.subtract(1, wt, out=wt)
        np.maximum(wt, 0, out=wt)
        wt *= wt
        np.copyto(wt, 1, where=~self.inside[r0:r1])  # only the refined pixels are weighed

    def update(self, index: int, last: bool) -> float:
        # d += clip(plane(centre) - d) where the window has a gradient; the largest move
        r0, r1 = self.strips[index]
        if not self.busy[index]:
            self.ok[r0:r1] = False
            return 0.0
        a0, a1, o0, o1 = span = self.span(index)
        half = max(self.half, 1)
        # the plane on every pass where a window needs one; a strip without such a window
        # fits a constant before the last pass (the cheaper box sums)
        plane = self.affine and (last or self.sloped[index])
        if plane and self.needed is not None and _COMPACT:
            assert self.slope_x is not None and self.slope_y is not None
            assert self.planar is not None
            # the shifted windows' slopes are read after the last pass only
            needed = self.needed if last else self.planar
            step, has = compact_plane(self.moments, self.gg[a0:a1], self.num[a0:a1], span,
                                      self.half, needed[r0:r1], self.inside[r0:r1],
                                      self.planar[r0:r1], self.slope_x[r0:r1],
                                      self.slope_y[r0:r1])
        elif plane:  # a constant fit on a slant is off by the slope × the weights' centroid
            assert self.slope_x is not None and self.slope_y is not None
            wm = [x[o0:o1] for x in self.moments.weights(self.gg[a0:a1])]
            bm = [x[o0:o1] for x in self.moments.rhs(self.num[a0:a1])]
            step, p1, p2, has = solve_plane(wm, bm, True)
            if self.planar is not None:  # the constant fit (bm[0], normalised) where it fits
                np.copyto(step, bm[0], where=~self.planar[r0:r1])
            assert p1 is not None and p2 is not None
            self.slope_x[r0:r1] = p1 * (1 / half)
            self.slope_y[r0:r1] = p2 * (1 / half)
        else:
            step = self.box(self.num[a0:a1], tag="u-num")[o0:o1]
            den = self.box(self.gg[a0:a1], tag="u-den")[o0:o1]
            has = den > 0
            step /= np.where(has, den, 1)
        o = self.ok[r0:r1]
        np.logical_and(has, self.inside[r0:r1], out=o)
        if self.stretch is not None and self.planar is not None and self.slope_x is not None:
            # the next pass's 1 / (1 - ∂d/∂x) where this one fitted a plane (a slope above
            # _MAX_SLOPE is no match: the surface would hide itself from the right view)
            fitted = np.logical_and(o, self.planar[r0:r1], out=scratch("u-fit", o.shape, bool))
            stretch = self.stretch[r0:r1]
            if fitted.any():
                np.clip(self.slope_x[r0:r1], -_MAX_SLOPE, _MAX_SLOPE, out=stretch)
                np.subtract(1, stretch, out=stretch)
                np.divide(1, stretch, out=stretch)
                np.copyto(stretch, 1, where=~fitted)
                self.stretched[index] = True
            elif self.stretched[index]:
                stretch[...] = 1
                self.stretched[index] = False
        step += self.mean
        step -= self.d[r0:r1]
        step *= o
        np.clip(step, -self.params.max_change, self.params.max_change, out=step)
        self.d[r0:r1] += step
        return float(np.abs(step).max())

    def noise_scale(self) -> float:
        # Tukey's constant times the residuals' robust spread (MAD), on a subsample; at least
        # _TUKEY_FLOOR of the view's RMS (on clean data the MAD is the interpolation's error
        # alone and would call any slight model error another surface)
        sub = self.resid[::4, ::4][self.inside[::4, ::4]]
        if sub.size <= 100:
            return 0.0
        return max(4.685 * 1.4826 * float(np.median(sub)), _TUKEY_FLOOR * self.signal)

    def one_pass(self, last: bool) -> float:
        list(self.pool.map(self.terms, self.indices))
        if self.params.robust:
            self.scale = self.noise_scale()
            if self.scale > 0:
                list(self.pool.map(self.weigh, self.indices))
        return max(self.pool.map(self.update, self.indices, [last] * len(self.strips)))

    def after_first_pass(self) -> bool:
        """The first pass's slopes: the planes they call for and the right views they need.

        The slopes of the least-squares plane through the first-pass estimates that
        converged, over three windows on 3 × 3 px block means
        (:func:`~ocfn.refine.edges.coarse_slopes`; far less noisy than SGBM's start, whose
        errors are correlated over its block), decide two things from the next pass on:

        * a window sloped by more than ``plane_slope`` px/px takes the plane whatever its
          start's spread (at ~0.1 px/px that spread sits at ``plane_spread``, and at the edge
          of the start, where the window's valid pixels' centroid lies off its centre, the
          constant fit is off by the slope times that offset);
        * every refined pixel of a block whose slope, rounded to ``warp_step`` px/px, reaches
          ``warp_from`` has its residual taken on the right view pre-filtered with the
          kernels of its bin's warp (:func:`~ocfn.refine.prefilter.warped_prefilter`),
          filtered on the part of the view the bin's matches use only.

        Returns whether anything changed.
        """
        params = self.params
        if not (self.affine and self.planar is not None and self.edge is not None
                and (params.plane_slope is not None or params.warp_step is not None)):
            return False
        h, w = self.h, self.w
        # the estimates that moved less than max_change (one clipped has not converged)
        good = np.abs(self.d - self.d0) < params.max_change
        good &= self.ok
        sx, sy, counted = coarse_slopes(good, self.d, self.mean, params.window,
                                        block=_SLOPE_BLOCK, max_spread=_SLOPE_FIT_PX)
        good &= self.active
        changed = False
        if params.plane_slope is not None:
            more = upsample(counted & (np.hypot(sx, sy) > params.plane_slope), _SLOPE_BLOCK,
                            (h, w))
            more &= good
            more &= ~self.planar
            if more.any():
                self.planar |= more
                self.plan_planes()
                changed = True
        if params.warp_step is None or self.raw_right is None:
            return changed
        # every pixel refined in a binned block, converged or not: a window whose pixels take
        # their residuals on differently filtered views mixes targets that disagree
        return self.warp_bins(self.active, sx, sy, counted) or changed

    def warp_bins(self, refined: np.ndarray, sx: np.ndarray, sy: np.ndarray,
                  counted: np.ndarray) -> bool:
        """Bin the block slopes (``sx``, ``sy`` where ``counted``) to ``warp_step`` and
        pre-filter the right view for each bin that holds at least one slope window's worth
        of the pixels ``refined`` (:meth:`after_first_pass`); whether any pixel was binned."""
        params = self.params
        step = params.warp_step
        assert step is not None and self.raw_right is not None
        top = int(round(_MAX_SLOPE / step))
        low = params.warp_from / step  # bins below it keep the view filtered alike
        bx = np.clip(np.rint(sx / step), -top, top)
        by = np.clip(np.rint(sy / step), -top, top)
        binned = counted & ((np.abs(bx) >= low) | (np.abs(by) >= low))
        if not binned.any():
            return False
        codes_b = np.where(binned, (bx + top) * (2 * top + 1) + by + top, -1).astype(np.int16)
        key = upsample(codes_b, _SLOPE_BLOCK, (self.h, self.w))
        key[~refined] = -1
        flat = np.flatnonzero(key >= 0)
        if flat.size == 0:
            return False
        codes_of = key.ravel()[flat]
        order = np.argsort(codes_of, kind="stable")
        flat, codes_of = flat[order], codes_of[order]
        codes, firsts, counts = np.unique(codes_of, return_index=True, return_counts=True)
        self.bin = np.full(key.shape, -1, np.int16)
        least = (_SLOPE_BLOCK * params.window) ** 2  # a bin smaller than one slope window
        reach = 2 * params.max_change + 3  # how far the right columns may move over the passes
        for code, first, count in zip(codes, firsts, counts, strict=True):
            if count < least:
                continue
            gx = step * (int(code) // (2 * top + 1) - top)
            gy = step * (int(code) % (2 * top + 1) - top)
            ys, xs = np.divmod(flat[first:first + count], self.w)
            self.bin[ys, xs] = len(self.warped)
            gauss, box = warped_kernels(gx, gy, sigma=params.sigma, highpass=params.highpass)
            pad = sum(k.shape[0] // 2 for k in (gauss, box) if k is not None)
            if box is not None and params.normalise:  # the contrast's box on top
                pad += box.shape[0] // 2
            # the rows and the right view's columns the bin's matches use, filtered with a
            # margin for the kernels and the spline's prefilter (exact away from its edges)
            lo, hi = int(ys.min()), int(ys.max()) + 1
            right_x = xs - self.d0[ys, xs]
            c0 = max(int(np.floor(right_x.min() - reach)) - pad - bspline.REACH, 0)
            c1 = min(int(np.ceil(right_x.max() + reach)) + pad + bspline.REACH, self.w)
            a0, a1 = max(lo - pad, 0), min(hi + pad, self.h)
            view = warped_prefilter(self.raw_right[a0:a1, c0:c1], gx, gy, sigma=params.sigma,
                                    highpass=params.highpass, normalise=params.normalise)
            self.warped.append((lo, c0, int(xs.min()), int(xs.max()) + 1,
                                bspline.coefficients(view[lo - a0:hi - a0])))
        if not self.warped:
            self.bin = None
            return False
        self.strip_bins = [[int(b) for b in np.unique(self.bin[r0:r1]) if b >= 0]
                           for r0, r1 in self.strips]
        log.debug("refine_disparity: %d slope bin(s) of %g px/px, %d px", len(self.warped),
                  step, int(np.count_nonzero(self.bin >= 0)))
        return True

    def iterate(self) -> int:
        """The Gauss-Newton passes; returns how many ran."""
        params = self.params
        for it in range(params.iterations):
            last = it == params.iterations - 1
            moved = self.one_pass(last)
            if it == 0 and not last and self.after_first_pass():
                continue  # planes or binned views change the fit: no early stop
            if moved < params.tol and not last:
                if self.affine:  # one more pass for the plane and the shifted windows' slopes
                    self.one_pass(True)
                    return it + 2
                return it + 1
        return params.iterations

    # -- acceptance -------------------------------------------------------------------------

    def finish(self, index: int) -> None:
        # textured windows, small moves
        r0, r1 = self.strips[index]
        a0, a1, o0, o1 = self.span(index)
        o = self.ok[r0:r1]
        lost = self.unmatched[r0:r1]
        np.logical_and(self.valid[r0:r1], ~self.inside[r0:r1], out=lost)
        lost &= self.active[r0:r1]  # refined, but the match left the right view
        o &= self.box(self.grad_l2[a0:a1], True)[o0:o1] >= self.threshold
        o &= np.abs(self.d[r0:r1] - self.d0[r0:r1]) <= self.params.max_change
        if self.params.robust and self.scale > 0:  # its neighbourhood matches nothing: occluded
            occluded = (cv2.blur(self.weight[a0:a1], (3, 3), borderType=cv2.BORDER_REFLECT)[o0:o1]
                        < _OCCLUDED)
            occluded &= self.active[r0:r1]
            lost |= occluded
            o &= ~occluded

    def accept(self) -> None:
        """The acceptance tests, then the shifted windows' planes at depth edges."""
        self.grad_l2 *= self.inside
        self.threshold = self.params.min_texture * self.ref_level
        list(self.pool.map(self.finish, self.indices))
        if not (self.affine and self.spread is not None):
            return
        assert self.edge is not None and self.slope_x is not None and self.slope_y is not None
        found = shifted_windows(self.d, self.d0, self.ok, self.edge, self.spread, self.slope_x,
                                self.slope_y, self.half, self.params.max_change, self.strips)
        if self.params.robust and self.scale > 0 and found is not None and found[0].size:
            # a pixel given a shifted window's plane must match there itself: an occluded
            # pixel next to a nearer surface (SGBM fattens it) does not
            ys, xs = found
            weight, inside = self.weight_at(ys, xs, self.d[ys, xs])
            fits = inside & (weight >= _OCCLUDED)
            self.ok[ys[~fits], xs[~fits]] = False
            self.unmatched[ys[~fits], xs[~fits]] = True

    def weight_at(self, ys: np.ndarray, xs: np.ndarray, d: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
        """The Tukey weight of the residual of the pixels ``(ys, xs)`` matched at ``d`` (1-D),
        and whether each match lies inside the right view's spline."""
        whole = np.floor(d)
        n = (xs - 1).astype(np.float32) - whole
        f = whole + 1 - d
        value = evaluate_at(self.coeffs, n, f, ys.astype(np.float32))
        u = (self.L[ys, xs] - value) / self.scale
        return np.square(1 - np.minimum(u * u, 1)), (n >= 1) & (n <= self.w - 3)

    def starts_that_match(self) -> None:
        """For ``on_reject="start"``: a start value kept must match there itself.

        The Tukey weights of the residuals at the start disparities, with the refined pixels'
        own weights, averaged over 3×3 as in :meth:`finish`: an unrefined pixel whose
        neighbourhood keeps less than ``_OCCLUDED`` of its weight at SGBM's value (an
        occluded pixel given a nearer surface's disparity: SGBM's fattening), or whose match
        at its start leaves the right view, matches nothing and gets no value. (Averaged over
        the column alone, 1×3, it dropped more correct matches on the Middlebury scenes and
        kept more of a synthetic occluded strip.)
        """
        keep = self.valid & ~self.ok & ~self.unmatched
        if not (self.params.robust and self.scale > 0 and keep.any()):
            return
        # the weights at the start, on the unrefined pixels of the kept ones' neighbourhoods
        near = cv2.dilate(keep.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        ys, xs = np.nonzero(near & ~self.ok)
        at_start, inside = self.weight_at(ys, xs, self.d0[ys, xs])
        weight = self.weight.copy()  # the refined pixels keep their own
        weight[ys, xs] = np.where(inside, at_start, 0)
        off_view = np.zeros(keep.shape, bool)
        off_view[ys, xs] = ~inside
        mean = cv2.blur(weight, (3, 3), borderType=cv2.BORDER_REFLECT)
        self.unmatched |= keep & ((mean < _OCCLUDED) | off_view)

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        d, reject = self.d, ~self.ok
        self.unmatched &= reject
        how = self.params.on_reject
        if how == "nan":
            d[reject] = np.nan
        else:
            d[reject] = self.disparity[reject]
            if how == "start":
                d[self.unmatched] = np.nan
        d[~self.valid] = np.nan
        return d, self.ok & self.valid


def refine_disparity(left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
                     params: RefineParams = _DEFAULTS, *, prefiltered: bool = False,
                     raw_right: np.ndarray | None = None) -> np.ndarray:
    """Refine a disparity map to unbiased sub-pixel precision (:mod:`ocfn.refine`).

    The disparity of :func:`refine_with_mask`, without the mask; parameters, returns and
    raises as there.
    """
    return refine_with_mask(left, right, disparity, params, prefiltered=prefiltered,
                            raw_right=raw_right)[0]


def refine_with_mask(left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
                     params: RefineParams = _DEFAULTS, *, prefiltered: bool = False,
                     raw_right: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Refine a disparity map to unbiased sub-pixel precision, and say which pixels were.

    Parameters
    ----------
    left, right : ndarray, shape (H, W)
        The rectified views (any numeric dtype, grey or BGR; full bit depth is best: use the
        rectified 12/16-bit data, not SGBM's 8-bit copy).
    disparity : ndarray, shape (H, W), float, px
        Starting disparity ``x_left - x_right`` (e.g. :func:`ocfn.stereo.compute_disparity`),
        NaN where unknown; it must be within ~0.5 px of the truth where valid.
    params : RefineParams
    prefiltered : bool
        ``left`` and ``right`` are already :func:`~ocfn.refine.prefilter` ed with
        ``params.sigma``, ``params.highpass`` and ``params.normalise`` (float32), e.g. by
        :func:`~ocfn.refine.prefilter_pair`, to share the work with
        :func:`ocfn.verify.distinct_matches`.
    raw_right : ndarray, shape (H, W), optional
        With ``prefiltered``: the right view before its pre-filter, for the pre-filters that
        follow a slant (``params.warp_step``; without it a prefiltered run filters alike
        everywhere). Without ``prefiltered`` the right view itself is used.

    Returns
    -------
    disparity : ndarray, shape (H, W), float32, px
        Refined disparity; NaN where the input was NaN; where the pixel was not refined, its
        start value or NaN as ``params.on_reject`` says.
    refined : ndarray, shape (H, W), bool
        The pixels whose value is the refinement's estimate.

    Raises
    ------
    FrameError
        Shapes differ or an image holds NaN/inf.
    """
    disparity = np.asarray(disparity, dtype=np.float32)
    L = prepare(left, params, "left view", prefiltered)
    R = prepare(right, params, "right view", prefiltered)
    if L.shape != R.shape or L.shape != disparity.shape:
        raise FrameError(f"refine_disparity needs equal shapes, got left {L.shape}, right "
                         f"{R.shape}, disparity {disparity.shape}")
    if not np.isfinite(disparity).any():
        log.debug("refine_disparity: no start disparity, nothing to refine")
        return np.full(L.shape, np.nan, np.float32), np.zeros(L.shape, bool)
    began = time.perf_counter()
    raw = None
    if params.warp_step is not None and params.model == "affine":
        raw = right if not prefiltered else raw_right
        if raw is not None:
            raw = np.asarray(raw)
            raw = grey(raw, name="right view") if raw.ndim == 3 else raw
            if raw.shape != L.shape:
                raise FrameError(f"refine_disparity: raw_right has shape {raw.shape}, the views "
                                 f"{L.shape}")
    run = _Refinement(L, R, disparity, params, raw)
    run.start()
    passes = run.iterate()
    run.accept()
    if params.on_reject == "start":
        run.starts_that_match()
    out, refined = run.result()
    if log.isEnabledFor(logging.DEBUG):
        log.debug("refine_disparity: %d×%d px, %d pass(es), %.1f %% of the valid start refined, "
                  "Tukey scale %.3g, %.3f s", L.shape[1], L.shape[0], passes,
                  100.0 * np.count_nonzero(run.ok) / max(int(np.count_nonzero(run.valid)), 1),
                  run.scale, time.perf_counter() - began)
    return out, refined


def second_look(left: np.ndarray, right: np.ndarray, start: np.ndarray, disparity: np.ndarray,
                refined: np.ndarray, params: RefineParams = _DEFAULTS
                ) -> tuple[np.ndarray, np.ndarray]:
    """Refine again, without the pre-blur, the pixels a first refinement did not refine.

    :func:`refine_with_mask` runs once more from the same start on the views with
    ``params.sigma`` set to 0 (the high-pass kept), and every valid start pixel the first run
    did not refine and this one does takes this one's estimate
    (:attr:`~ocfn.refine.RefineParams.second_look`). The first run's estimates are kept as they
    are, bit for bit.

    Parameters
    ----------
    left, right : ndarray, shape (H, W)
        The rectified views, not pre-filtered (as :func:`refine_with_mask` takes them).
    start : ndarray, shape (H, W), float, px
        The start both runs refine (SGBM's disparity), NaN where unknown.
    disparity, refined : ndarray, shape (H, W)
        The first run's result (:func:`refine_with_mask`).
    params : RefineParams
        The first run's settings; the second run uses them with ``sigma`` 0.

    Returns
    -------
    disparity : ndarray, shape (H, W), float32, px
        ``disparity`` with the second look's estimates where the first run had none of its own.
    looked : ndarray, shape (H, W), bool
        The pixels that took the second look's estimate (disjoint from ``refined``).
    """
    disparity = np.asarray(disparity, dtype=np.float32)
    refined = np.asarray(refined, dtype=bool)
    start = np.asarray(start, dtype=np.float32)
    if not (start.shape == disparity.shape == refined.shape):
        raise FrameError(f"second_look needs equal shapes, got start {start.shape}, disparity "
                         f"{disparity.shape}, refined {refined.shape}")
    pending = np.isfinite(start) & ~refined
    if params.sigma == 0 or not pending.any():  # the first run was the unblurred one
        return disparity.copy(), np.zeros(disparity.shape, bool)
    began = time.perf_counter()
    unblurred = dataclasses.replace(params, sigma=0.0, second_look=False)
    again, done = refine_with_mask(left, right, start, unblurred)
    looked = pending & done
    out = disparity.copy()
    out[looked] = again[looked]
    if log.isEnabledFor(logging.DEBUG):
        left_out = int(np.count_nonzero(pending))
        log.debug("second_look: %.1f %% of the %d px the first run left unrefined refined "
                  "without the pre-blur, %.3f s", 100.0 * np.count_nonzero(looked) / left_out,
                  left_out, time.perf_counter() - began)
    return out, looked
