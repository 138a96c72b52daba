"""Depth edges in the refinement's windows: the start disparities' spread and shifted windows.

A window whose start disparities do not fit one plane straddles a depth edge
(:func:`start_spread`): it is not refined, and its centre pixel takes the plane of a
neighbouring window shifted half a window to one side (:func:`shifted_windows`), whose slopes
the last pass computes where :func:`plane_needed` says.
"""

from __future__ import annotations

import cv2
import numpy as np

from ocfn import bspline
from ocfn.pool import scratch, shared_pool
from ocfn.refine.moments import WindowMoments, solve_plane, window_sum
from ocfn.refine.params import RefineParams

__all__ = ["evaluate_at", "plane_needed", "shifted_windows", "start_spread", "upsample",
           "coarse_slopes"]


def start_spread(moments: WindowMoments, params: RefineParams, valid: np.ndarray,
                 d0: np.ndarray, mean: np.float32, span: tuple[int, int, int, int],
                 spread: np.ndarray, active: np.ndarray, planar: np.ndarray,
                 edge: np.ndarray | None) -> None:
    """The spread of the valid start disparities in each window of one strip.

    The standard deviation of the valid start disparities about the window's mean and, for a
    full window (every start valid) with ``model="affine"``, about its best plane (the plane's
    slopes on the orthogonal coordinates t, s: S(t c) / S(t²), which remove S(t c)² / (N² q)
    of the variance).

    Parameters
    ----------
    valid, d0 : ndarray, shape (a1 - a0, W)
        Where the start is known, and the start (0 where unknown), on the strip widened by
        half a window either side (``span``, :func:`ocfn.pool.halo`).
    mean : float32
        The mean valid start disparity (the centring, for precision).
    spread, active, planar, edge : ndarray, shape (r1 - r0, W)
        Written on the strip's own rows: the spread (px), ``valid & (spread <= max_spread)``,
        where the window needs a plane (``model="affine"``: spread about the mean above
        ``plane_spread``), and the valid pixels that are not active (``edge``, affine only).
    """
    if params.max_spread is None:
        raise ValueError("start_spread needs params.max_spread")
    a0, a1, o0, o1 = span
    window = params.window
    affine = params.model == "affine"
    full = np.float32(window * window)
    q = float(np.mean(moments.k1 ** 2))  # mean t^2 along one axis of the window
    shape = (a1 - a0, d0.shape[1])
    m = scratch("s-m", shape)
    m[...] = valid
    centred = np.subtract(d0, mean, out=scratch("s-c", shape))
    centred *= m
    n = window_sum(m, window, "s-n")[o0:o1]
    s1 = window_sum(centred, window, "s-1")[o0:o1]
    s2 = window_sum(np.square(centred, out=scratch("s-cc", shape)), window, "s-2")[o0:o1]
    whole = n == full
    np.maximum(n, 1, out=n)
    s1 /= n
    s1 *= s1
    s2 /= n
    s2 -= s1
    if affine:  # the plane only where one disparity per window does not fit
        np.greater(s2, params.plane_spread ** 2, out=planar)
        su = moments.moment(centred, 1, 0)[o0:o1]
        sv = moments.moment(centred, 0, 1)[o0:o1]
        su *= su
        sv *= sv
        su += sv
        su *= whole
        su *= np.float32(1 / (full * full * q))
        s2 -= su
    np.maximum(s2, 0, out=s2)
    np.sqrt(s2, out=spread)
    own = valid[o0:o1]
    np.logical_and(own, spread <= params.max_spread, out=active)
    if affine and edge is not None:  # a depth edge in the window: a shifted window's plane
        np.logical_not(active, out=edge)
        edge &= own


def _block_planes(moments: WindowMoments, valid: np.ndarray, values: np.ndarray,
                  max_spread: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The least-squares plane through the valid values of each window of a whole image.

    Returns its slopes along x and y (per pixel of ``values``' grid, 0 where the window cannot
    fix one) and where it counts: a well-conditioned plane through at least a quarter of a
    window of valid values, which fit it with a residual standard deviation of at most
    ``max_spread`` (no depth edge in the window).
    """
    side = moments.k1.size
    m = valid.astype(np.float32)
    n = window_sum(m, side, "w-n")
    squares = window_sum(np.square(values), side, "w-2")
    sums = [b.copy() for b in moments.rhs(values)]  # S(c), S(t c), S(s c)
    p0, p1, p2, has = solve_plane(moments.weights(m), [b.copy() for b in sums], True,
                                  scratch=False)
    assert p1 is not None and p2 is not None
    # the residual variance about the plane, (S(c²) - p · S) / n (the normal equations)
    squares -= p0 * sums[0]
    squares -= p1 * sums[1]
    squares -= p2 * sums[2]
    counted = has & (n >= np.float32(0.25 * side * side))
    counted &= squares <= np.float32(max_spread ** 2) * n
    half = np.float32(1 / max(side // 2, 1))
    return p1 * half, p2 * half, counted


def coarse_slopes(valid: np.ndarray, values: np.ndarray, mean: np.float32, window: int, *,
                  block: int, max_spread: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plane slopes over ``window × block`` px, fitted on ``block × block`` means.

    The values are averaged over blocks of ``block × block`` px from the image's corner (a
    block counts where at least half its pixels are valid) and the planes fitted over
    ``window × window`` blocks: the same large-window slopes for a ninth of the work at
    ``block = 3``. :func:`upsample` gives every pixel its block's result.

    Returns
    -------
    slope_x, slope_y : ndarray, shape (ceil(H / block), ceil(W / block)), float32, px/px
    counted : ndarray, same shape, bool
        Where the block's plane counts (:func:`_block_planes`: enough valid blocks, a
        well-conditioned plane they fit within ``max_spread``; the centre block need not be
        valid itself).
    """
    m = valid.astype(np.float32)
    c = np.zeros(valid.shape, np.float32)
    np.subtract(values, mean, out=c, where=valid)

    def block_sums(a: np.ndarray) -> np.ndarray:  # sums over block × block from the corner
        return cv2.boxFilter(a, -1, (block, block), anchor=(0, 0), normalize=False,
                             borderType=cv2.BORDER_CONSTANT)[::block, ::block]

    sum_m, sum_c = block_sums(m), block_sums(c)
    good = sum_m >= 0.5 * block * block
    means = np.divide(sum_c, np.maximum(sum_m, 1), out=np.zeros_like(sum_c), where=good)
    sx, sy, counted = _block_planes(WindowMoments(window), good, means, max_spread)
    return sx * np.float32(1 / block), sy * np.float32(1 / block), counted


def upsample(blocks: np.ndarray, block: int, shape: tuple[int, int]) -> np.ndarray:
    """Every pixel of an image of ``shape`` given its ``block × block`` block's value."""
    h, w = shape
    hb, wb = blocks.shape
    src = blocks.view(np.uint8) if blocks.dtype == bool else blocks
    out = cv2.resize(src, (wb * block, hb * block), interpolation=cv2.INTER_NEAREST)[:h, :w]
    return out.view(bool) if blocks.dtype == bool else out


def plane_needed(planar: np.ndarray, edge: np.ndarray, half: int, rows: tuple[int, int],
                  out: np.ndarray) -> None:
    """Where the affine model's last pass needs the window's plane, on the rows ``r0:r1`` of
    ``out``: its centre value where the start disparities spread (``planar``), its slopes at
    the centres of the shifted windows that :func:`shifted_windows` may give to the pixels
    ``edge`` (``half`` px to the left, right, above or below of one)."""
    r0, r1 = rows
    h = edge.shape[0]
    o = out[r0:r1]
    o[...] = planar[r0:r1]
    if half < 1:
        return
    e = edge[r0:r1]
    o[:, :-half] |= e[:, half:]
    o[:, half:] |= e[:, :-half]
    # the rows r0 - half .. r1 - half and r0 + half .. r1 + half (clipped to the image)
    up0, up1 = max(r0 - half, 0), max(r1 - half, 0)
    if up1 > up0:
        o[up0 + half - r0:r1 - r0] |= edge[up0:up1]
    dn0, dn1 = min(r0 + half, h), min(r1 + half, h)
    if dn1 > dn0:
        o[:dn1 - dn0] |= edge[dn0:dn1]


def evaluate_at(coeffs: list[np.ndarray], n: np.ndarray, f: np.ndarray, rows: np.ndarray
                 ) -> np.ndarray:
    """The spline at scattered points (1-D arrays), in rows of 1024 (``remap`` is 2-D and
    limited to 32767 px a side)."""
    size = n.size
    cols = 1024
    total = -(-size // cols) * cols

    def shaped(a: np.ndarray) -> np.ndarray:
        out = np.zeros(total, np.float32)
        out[:size] = a
        return out.reshape(-1, cols)

    value, _ = bspline.evaluate(coeffs, shaped(n), shaped(f), shaped(rows))
    return value.ravel()[:size]


def shifted_windows(d: np.ndarray, d0: np.ndarray, ok: np.ndarray, edge: np.ndarray,
                    spread: np.ndarray, slope_x: np.ndarray, slope_y: np.ndarray, half: int,
                    max_change: float, strips: list[tuple[int, int]]
                    ) -> tuple[np.ndarray, np.ndarray] | None:
    """Give the pixels ``edge`` (an edge in their window) the plane of a shifted window.

    Candidates are the refined windows centred ``half`` px to the left, right, above and
    below, which all hold the pixel; their plane is evaluated at the pixel. Of the candidates
    that agree with the pixel's own start within ``max_change``, the one whose start
    disparities fit a plane best (smallest ``spread``) wins. ``d`` and ``ok`` are updated in
    place; returns the rows and columns of the pixels given a plane. The candidates are read
    on the edge pixels only (per strip of rows ``strips``, on the shared pool), all before any pixel
    moves, so they see the refined planes, not pixels already given a shifted one.
    """
    h, w = d.shape
    if half < 1:
        return None
    offsets = ((0, -half), (0, half), (-half, 0), (half, 0))

    flat = [a.reshape(-1) for a in (d, d0, ok, spread, slope_x, slope_y)]
    d_, d0_, ok_, spread_, sx_, sy_ = flat

    def strip(rows: tuple[int, int]) -> tuple[np.ndarray, np.ndarray] | None:
        r0, r1 = rows
        at = np.flatnonzero(edge[r0:r1])  # flat indices in the strip, then in the image
        if at.size == 0:
            return None
        at += r0 * w
        ys, xs = np.divmod(at, w)
        start = d0_.take(at)
        best = np.full(at.shape, np.inf, np.float32)
        value = np.zeros(at.shape, np.float32)
        for oy, ox in offsets:
            # the targets whose candidate centre (y + oy, x + ox) lies in the image
            if ox:
                inside = (xs >= -ox) & (xs < w - ox)
            else:
                inside = (ys >= -oy) & (ys < h - oy)
            here = np.flatnonzero(inside)
            there = at.take(here)
            there += oy * w + ox
            # refined candidates whose start fits a plane better than the best so far
            keep = ok_.take(there)
            here, there = here[keep], there[keep]
            score = spread_.take(there)
            keep = score < best.take(here)
            here, there, score = here[keep], there[keep], score[keep]
            if ox:
                cand = sx_.take(there) * np.float32(-ox)
            else:
                cand = sy_.take(there) * np.float32(-oy)
            cand += d_.take(there)
            take = np.abs(cand - start.take(here)) <= max_change
            chosen = here[take]
            best[chosen] = score[take]
            value[chosen] = cand[take]
        found = np.isfinite(best)
        return at[found], value[found]

    parts = [p for p in shared_pool().map(strip, strips) if p is not None]
    if not parts:
        return None
    at, value = (np.concatenate(a) for a in zip(*parts, strict=True))
    d_[at] = value
    ok_[at] = True
    return np.divmod(at, w)

