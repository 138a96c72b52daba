"""A start for steep slants along x: SGBM on a right view stretched along x, per tile of columns.

A plane whose disparity grows by ``s`` px per px along x is foreshortened in the right view by
``1 - s``: at 0.5 px/px a left window of 9 columns sees 4.5 right columns, SGBM's square blocks
no longer match and the refinement (:func:`ocfn.refine.refine_disparity`) has no start within
its half-pixel reach. Stretching the right view along x by ``k = 1 / (1 - s)`` undoes the
foreshortening, and SGBM matches the stretched pair as a near fronto-parallel one.

A stretch about one centre turns a disparity ``d`` at the left column ``x`` into
``dd = (1 - k)(x - c) + k (d - d_mid)`` on the stretched grid: a range that grows by
``(k - 1)`` px per column away from ``c``. The view is therefore matched per tile of ``tile``
columns, each stretched about its own centre, with SGBM's range the tile's ``dd`` range; the
matches map back to ``d = d_mid + (dd - (1 - k)(x - c)) / k`` (SGBM's sub-pixel error shrinks
by ``k``).

:func:`refine_with_slant_start` refines from SGBM's own start and from this one and keeps, per
pixel, the refined answer whose window matches best (least mean squared residual of the
pre-filtered views over the refinement's window) where the two differ by more than
``max_change``, and the stretched start's where SGBM's start gave none: on a surface SGBM
matches, both starts give the same answer (SGBM's is kept) or the stretched one none; where
SGBM's start failed, the stretched one's.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ocfn.image import grey
from ocfn.refine.driver import refine_disparity
from ocfn.refine.params import RefineParams
from ocfn.refine.prefilter import prepare
from ocfn.stereo import DisparityRange, StereoParams, compute_disparity, prepare_pair

__all__ = ["match_cost", "refine_with_slant_start", "stretched_start"]

_MARGIN = 8  # columns matched beyond a tile on either side (SGBM's blocks at its edges)
_STEREO = StereoParams()
_REFINE = RefineParams()


def stretched_start(left: np.ndarray, right: np.ndarray, search: DisparityRange, *,
                    stretch: float = 2.0, tile: int = 128,
                    params: StereoParams = _STEREO) -> np.ndarray:
    """SGBM disparity on the left grid from a right view stretched along x by ``stretch``.

    Parameters
    ----------
    left, right : ndarray, shape (H, W)
        The rectified views (any dtype :func:`ocfn.stereo.compute_disparity` takes).
    search : DisparityRange
        The disparities searched on the original views, px.
    stretch : float
        ``k``: the right view is sampled ``k`` times more densely along x, which matches a
        slope of ``1 - 1 / k`` px/px (0.5 for ``k = 2``) as a fronto-parallel plane.
    tile : int
        Columns per tile, each stretched about its own centre, px.
    params : StereoParams
        SGBM's settings.

    Returns
    -------
    ndarray, shape (H, W), float32, px
        ``x_left - x_right`` on the left view's grid, NaN where SGBM found no match.
    """
    if stretch < 1 or tile < 16:
        raise ValueError(f"stretch must be >= 1 and tile >= 16, got {stretch}, {tile}")
    l8, r8 = prepare_pair(left, right)
    h, w = l8.shape
    out = np.full((h, w), np.nan, np.float32)
    k = float(stretch)
    d_lo, d_hi = search.min_disparity, search.max_disparity
    d_mid = 0.5 * (d_lo + d_hi)
    rows = np.arange(h, dtype=np.float32)[:, None]
    for x0 in range(0, w, tile):
        x1 = min(x0 + tile, w)
        c = 0.5 * (x0 + x1 - 1)
        # the stretched disparities of the tile (and its margins) over the whole search
        reach = (x1 - x0) / 2 + _MARGIN
        dd_lo = math.floor((1 - k) * reach - k * (d_hi - d_mid)) - 1
        dd_hi = math.ceil((k - 1) * reach + k * (d_hi - d_mid)) + 1
        num = 16 * math.ceil((dd_hi - dd_lo + 1) / 16)
        # left crop columns xa..xb: SGBM's blind band (left) and its reach (right) included
        xa = x0 - _MARGIN - max(dd_lo + num, 0)
        xb = x1 + _MARGIN + max(-dd_lo, 0)
        xs = np.arange(xa, xb, dtype=np.float32)
        crop_l = cv2.remap(l8, np.broadcast_to(xs[None, :], (h, xs.size)).astype(np.float32),
                           np.broadcast_to(rows, (h, xs.size)).astype(np.float32),
                           cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        # the stretched right view on the crop's grid: x_r = c - d_mid + (x - c) / k
        map_x = (c - d_mid) + (xs - c) / k
        crop_r = cv2.remap(r8, np.broadcast_to(map_x[None, :], (h, xs.size)).astype(np.float32),
                           np.broadcast_to(rows, (h, xs.size)).astype(np.float32),
                           cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        dd = compute_disparity(crop_l, crop_r, DisparityRange(dd_lo, num), params)
        part = dd[:, x0 - xa:x1 - xa]
        x = np.arange(x0, x1, dtype=np.float32)[None, :]
        d = d_mid + (part - (1 - k) * (x - c)) / k
        with np.errstate(invalid="ignore"):
            d[(d < d_lo - 0.5) | (d > d_hi + 0.5)] = np.nan  # outside the search asked for
        out[:, x0:x1] = d
    return out


def match_cost(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, window: int
               ) -> np.ndarray:
    """The variance of the residual ``L(x) - R(x - d(x))`` over a ``window``, per pixel.

    ``left``, ``right`` are grey views (any numeric dtype; not pre-filtered: a pre-filter
    applied to a foreshortened right view changes its texture, so a false match can fit those
    views as well as the true one). The residual's window mean is removed (an offset between
    the views does not count); the right view is sampled with OpenCV's bicubic (this only ranks
    candidates). Over the window's pixels that have a disparity; infinite where the pixel itself
    has none or fewer than half the window do (an isolated answer's own residual says little).
    """
    h, w = left.shape
    valid = np.isfinite(disparity)
    xs = np.arange(w, dtype=np.float32)[None, :] - np.where(valid, disparity, 0)
    ys = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)).astype(np.float32)
    warped = cv2.remap(np.asarray(right, np.float32), xs.astype(np.float32), ys,
                       cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    resid = np.asarray(left, np.float32) - warped
    resid[~valid] = 0
    size = (window, window)
    count = cv2.boxFilter(valid.astype(np.float32), -1, size, normalize=False,
                          borderType=cv2.BORDER_REFLECT)
    s1 = cv2.boxFilter(resid, -1, size, normalize=False, borderType=cv2.BORDER_REFLECT)
    s2 = cv2.boxFilter(resid * resid, -1, size, normalize=False, borderType=cv2.BORDER_REFLECT)
    s2 -= s1 * s1 / np.maximum(count, 1)
    cost = np.full((h, w), np.inf, np.float32)
    np.divide(s2, count, out=cost, where=valid & (count >= 0.5 * window * window))
    return cost


def refine_with_slant_start(left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
                            search: DisparityRange, params: RefineParams = _REFINE, *,
                            stretch: float = 2.0, tile: int = 128,
                            stereo: StereoParams = _STEREO,
                            views: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """:func:`~ocfn.refine.refine_disparity` from SGBM's start and from :func:`stretched_start`;
    per pixel SGBM's answer, or the other one where SGBM's start has none or the two differ by
    more than ``params.max_change`` and the other's window matches better (:func:`match_cost`).

    Parameters
    ----------
    left, right : ndarray, shape (H, W)
        The rectified views.
    disparity : ndarray, shape (H, W), float32, px
        SGBM's start on the original views (NaN where none).
    search : DisparityRange
        Its search range.
    params : RefineParams
    stretch, tile : float, int
        As :func:`stretched_start`.
    stereo : StereoParams
        SGBM's settings for the stretched start.
    views : (ndarray, ndarray), optional
        ``left`` and ``right`` already :func:`~ocfn.refine.prefilter` ed with ``params``
        (e.g. shared with :func:`ocfn.verify.distinct_matches`).

    Returns
    -------
    ndarray, shape (H, W), float32, px
        NaN where neither start was refined.
    """
    if views is None:
        views = (prepare(left, params, "left view", False),
                 prepare(right, params, "right view", False))
    L, R = views
    first = refine_disparity(L, R, disparity, params, prefiltered=True, raw_right=right)
    start = stretched_start(left, right, search, stretch=stretch, tile=tile, params=stereo)
    if not np.isfinite(start).any():
        return first
    second = refine_disparity(L, R, start, params, prefiltered=True, raw_right=right)
    # the same minimum from both starts: SGBM's answer; another one: the better match; no
    # answer from SGBM's start: the stretched start's
    with np.errstate(invalid="ignore"):
        other = ~(np.abs(second - first) <= params.max_change) & np.isfinite(second)
    gl, gr = grey(left, name="left view"), grey(right, name="right view")
    better = (match_cost(gl, gr, second, params.window)
              < match_cost(gl, gr, first, params.window))
    better |= np.isnan(first)
    better &= other
    return np.where(better, second, first).astype(np.float32)
