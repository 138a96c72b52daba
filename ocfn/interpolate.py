"""Fast hole filling of a sparse depth map: the ``Interp`` of the paper's eq. 8.

The paper fills the gaps of the cleaned stereo depth ``D_abs`` with "the bilinear interpolating
function". A literal implementation triangulates every valid pixel
(``scipy.interpolate.griddata(method="linear")``), which takes about 15 s on a 1200×1200 map.
This module interpolates along scan lines instead: each hole pixel takes the linear interpolation
between the nearest valid pixels to its left and right in its row, and above and below in its
column, and the two are blended with weights inversely proportional to the squared gap
lengths (the shorter span, the better estimate, dominates). Like
linear interpolation on a triangulation it is exact on planes, it bridges a hole from both
sides, and it returns the known values unchanged at valid pixels; it costs a few passes over the
image. A hole that touches the border on one side of a scan line takes the value of the one
valid neighbour on that line (the nearest-value extension the literal version also needs
outside the convex hull).

Only the pixels where the fused result depends on ``Interp`` need it (eq. 8 weights it by
``1 - w``), so :func:`fill_holes` takes an optional ``where`` mask and evaluates only there.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from ocfn.errors import FrameError

__all__ = ["EDGE_SIGMAS", "edge_strength", "fill_holes"]

#: an image edge that splits a hole run is stronger than this many noise deviations (the
#: robust spread of neighbour differences over the whole image): far above the noise, whose
#: largest of a million Gaussian differences is about 5 deviations
EDGE_SIGMAS = 8.0


def _scanline(
    values: np.ndarray, valid: np.ndarray, where: np.ndarray | None,
    cut: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Interpolate every hole run of every row between its two valid end pixels.

    Works on the runs of consecutive hole pixels, so the cost is one pass over the mask plus a
    few operations per hole pixel. Returns, for each hole pixel (row-major order, restricted to
    ``where``): its flat index, the interpolated value and its weight (1 / gap², gap in px;
    a run that touches the border extends its one valid neighbour as a gap of twice the distance).

    With ``cut`` (H, W), the strength of the image edge between each pixel and its next one
    along the line (> 0: a significant edge), a run bounded on both sides that holds a
    significant edge is split at its strongest one: each part extends its own end's value, with
    the weight of a one-sided extension (a hole across an occluding edge is filled from the side
    the image puts each pixel on, not bridged by a ramp).
    """
    height, width = valid.shape
    padded = np.ones((height, width + 2), dtype=bool)  # valid sentinels: runs never wrap rows
    padded[:, 1:-1] = valid
    step = np.diff(padded.ravel().view(np.int8))
    starts = np.flatnonzero(step == -1) + 1  # padded flat index of each run's first hole pixel
    stops = np.flatnonzero(step == 1) + 1  # padded flat index of the valid pixel after the run
    lengths = stops - starts
    row, first_col = np.divmod(starts, width + 2)
    first_col -= 1  # original column of the run's first hole pixel
    base = row * width + first_col  # flat index of the run's first hole pixel
    # per run: value = A + B·d and weight = 1 / (P + Q·d)², d = distance (px) from the pixel
    # before the run; both ends valid: linear over the gap; one end: that value, span 2·dist
    flat_values = values.ravel()
    has_lo = first_col > 0
    has_hi = first_col + lengths < width
    gap = (lengths + 1).astype(np.float32)
    z_lo = flat_values[np.where(has_lo, base - 1, 0)]
    z_hi = flat_values[np.where(has_hi, base + lengths, 0)]
    both = has_lo & has_hi
    coef_a = np.where(has_lo, z_lo, z_hi).astype(np.float32)
    coef_b = np.where(both, (z_hi - z_lo) / gap, 0.0).astype(np.float32)
    coef_p = np.where(both, gap, np.where(has_lo, 0.0, np.where(has_hi, 2.0 * gap, np.inf)))
    coef_q = np.where(both, 0.0, np.where(has_lo, 2.0, -2.0))
    coef_a[~(has_lo | has_hi)] = 0.0
    run = np.repeat(np.arange(starts.size, dtype=np.int32), lengths)
    offset = np.arange(run.size, dtype=np.int64) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    flat = base[run] + offset
    split = None
    if cut is not None and both.any():
        split = _split_points(cut.ravel(), base, lengths, both)
    if where is not None:
        keep = where.ravel()[flat]
        run, offset, flat = run[keep], offset[keep], flat[keep]
    dist = offset.astype(np.float32) + np.float32(1.0)
    out = coef_a[run] + coef_b[run] * dist
    weight = np.float32(1.0) / np.square(
        coef_p.astype(np.float32)[run] + coef_q.astype(np.float32)[run] * dist
    )
    if split is not None:
        at = split[run]  # the boundary after which the run's far part begins; -1: not split
        cut_run = at >= 0
        low = cut_run & (offset < at)
        high = cut_run & ~low
        out[low] = z_lo[run[low]]
        out[high] = z_hi[run[high]]
        weight[low] = np.float32(0.25) / np.square(dist[low])
        far = (lengths[run[high]] + 1).astype(np.float32) - dist[high]
        weight[high] = np.float32(0.25) / np.square(far)
    return flat, out, weight


def _split_points(
    cut: np.ndarray, base: np.ndarray, lengths: np.ndarray, both: np.ndarray
) -> np.ndarray:
    """Per run, the offset of its strongest significant edge (-1 where it has none).

    A run of ``n`` hole pixels starting at flat index ``base`` has ``n + 1`` boundaries, from
    the one after its low end (``base - 1``) to the one before its high end (``base + n - 1``);
    boundary ``s`` puts the run's pixels ``0 .. s - 1`` with the low end and the rest with the
    high end. Only runs bounded on both sides (``both``) are considered.
    """
    split = np.full(base.size, -1, dtype=np.int64)
    ids = np.flatnonzero(both)
    counts = lengths[ids] + 1
    first = np.cumsum(counts) - counts
    seg = np.repeat(np.arange(ids.size), counts)
    local = np.arange(seg.size, dtype=np.int64) - first[seg]
    strength = cut[(base[ids] - 1)[seg] + local]
    best = np.maximum.reduceat(strength, first)
    candidate = np.where(strength == best[seg], local, np.iinfo(np.int64).max)
    at = np.minimum.reduceat(candidate, first)
    split[ids] = np.where(best > 0, at, -1)
    return split


def edge_strength(
    guide: np.ndarray, *, sigmas: float = EDGE_SIGMAS
) -> tuple[np.ndarray, np.ndarray]:
    """The significant image edges between neighbouring pixels, along rows and along columns.

    ``|I(x+1) - I(x)|`` of the guide image (lightly smoothed, 3×3 Gaussian), in units of the
    image's own noise: the robust standard deviation of those differences over the whole image
    (``1.4826 · median``, most pixel pairs being noise, not edges), minus ``sigmas``. A value
    > 0 is an edge more than ``sigmas`` noise deviations strong.

    Returns
    -------
    (ndarray, ndarray), each shape (H, W), float32
        Along rows (entry ``[y, x]``: between ``x`` and ``x + 1``; last column 0) and along
        columns (entry ``[y, x]``: between ``y`` and ``y + 1``; last row 0).
    """
    image: np.ndarray = cv2.GaussianBlur(np.asarray(guide, dtype=np.float32), (3, 3), 0)
    rows: np.ndarray = np.zeros(image.shape, dtype=np.float32)
    cols: np.ndarray = np.zeros(image.shape, dtype=np.float32)
    np.abs(np.diff(image, axis=1), out=rows[:, :-1])
    np.abs(np.diff(image, axis=0), out=cols[:-1])
    noise = 1.4826 * float(np.median(np.concatenate([rows[:, :-1].ravel(), cols[:-1].ravel()])))
    noise = max(noise, 1e-12 * max(1.0, float(np.abs(image).max())))
    rows = rows / np.float32(noise) - np.float32(sigmas)
    cols = cols / np.float32(noise) - np.float32(sigmas)
    return rows, cols


def fill_holes(
    depth: np.ndarray, *, where: np.ndarray | None = None, guide: np.ndarray | None = None
) -> np.ndarray:
    """Fill the NaN pixels of a sparse depth map by scan-line linear interpolation (eq. 8 Interp).

    Parameters
    ----------
    depth : ndarray, shape (H, W), float32 or float64, mm
        Sparse depth, NaN where unknown (``D_abs``). Must hold at least one finite value.
    where : ndarray, shape (H, W), bool, optional
        Evaluate the interpolation only at these pixels; elsewhere the hole stays NaN. Valid
        pixels always keep their value. Default: every pixel.
    guide : ndarray, shape (H, W), optional
        An image of the same view (the rectified left image). A hole run bounded on both sides
        that holds a significant image edge (:func:`edge_strength`) is split there, each part
        taking its own end's value, instead of being bridged linearly. Default None.

    Returns
    -------
    ndarray, shape (H, W), same dtype as ``depth``
        ``depth`` with its holes filled (where requested).

    Examples
    --------
    >>> import numpy as np
    >>> d = np.array([[1.0, np.nan, 3.0], [np.nan, np.nan, np.nan], [5.0, np.nan, 7.0]])
    >>> fill_holes(d)[0].tolist(), fill_holes(d)[:, 2].tolist()
    ([1.0, 2.0, 3.0], [3.0, 5.0, 7.0])
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise FrameError(f"depth must be a 2-D map, got shape {depth.shape}")
    if depth.dtype not in (np.float32, np.float64):
        raise FrameError(f"depth must be float32 or float64 (mm), got {depth.dtype}")
    if where is not None:
        where = np.asarray(where, dtype=bool)
        if where.shape != depth.shape:
            raise FrameError(f"where has shape {where.shape}, expected {depth.shape} like depth")
    valid = np.isfinite(depth)
    if not valid.any():
        raise FrameError("depth has no finite value to interpolate from")
    if where is not None and not (where & ~valid).any():
        return depth.copy()
    values = depth.astype(np.float32, copy=False)
    cut_rows = cut_cols = None
    if guide is not None:
        guide = np.asarray(guide)
        if guide.shape != depth.shape:
            raise FrameError(f"guide has shape {guide.shape}, expected {depth.shape} like depth")
        cut_rows, cut_cols = edge_strength(guide)
    flat, z_row, w_row = _scanline(values, valid, where, cut_rows)
    out = depth.copy()
    if flat.size == 0:
        return out
    # the column pass runs on the transposed (contiguous) map so that it scans along rows too
    height, width = depth.shape
    flat_t, z_col, w_col = _scanline(
        np.ascontiguousarray(values.T),
        np.ascontiguousarray(valid.T),
        None if where is None else np.ascontiguousarray(where.T),
        None if cut_cols is None else np.ascontiguousarray(cut_cols.T),
    )
    col, row = np.divmod(flat_t, height)
    num = np.zeros(depth.size, dtype=np.float32)
    den = np.zeros(depth.size, dtype=np.float32)
    num[flat] = z_row * w_row
    den[flat] = w_row
    back = row * width + col
    num[back] += z_col * w_col
    den[back] += w_col
    num, den = num[flat], den[flat]
    filled = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
    orphans = den == 0
    if orphans.any():  # no valid pixel in the row nor the column: take the nearest valid pixel
        _, nearest = ndimage.distance_transform_edt(~valid, return_indices=True)
        r, c = np.divmod(flat[orphans], width)
        filled[orphans] = depth[nearest[0][r, c], nearest[1][r, c]]
    out.ravel()[flat] = filled.astype(depth.dtype, copy=False)
    return out
