"""Holes whose rim is one plane, filled with that plane (the fused map's ``D_scaled`` in them).

Where stereo has no match over a large area (a textureless label, a white sheet on a textured
board), eq. 8 hands the hole to the scaled prior. The embedded ``guided`` prior spreads the
stereo around the hole into it as a smooth average that stops at image edges; across a wide
hole on an inclined surface that average is not the surface, and its error grows toward the
middle (several mm on the inclined sheet). When the stereo all round the hole lies on one plane,
that plane is a better fill than any prior: a hole in a planar part is the same plane.

:func:`rim_plane_fill` takes each hole of at least ``min_area_px`` (the cleaning's region size:
smaller holes are bridged well by eq. 8's ``Interp``), its **rim** (the stereo pixels more than
``inner_px`` and at most ``inner_px + width_px`` from it) and fits a plane to the rim in
inverse depth (``1/Z`` is affine in the rectified pixel coordinates for any plane), by Huber
IRLS. The pipeline sets ``inner_px`` to the refinement's reach
(:attr:`ocfn.refine.RefineParams.reach_px`): the stereo right at a hole's edge is still pulled
by the image edge that bounds the hole (on the inclined sheet the first 3 px read 0.09–0.11 mm
far, those beyond 14 px within ±0.03 mm), and a plane from it would carry that pull into the
whole hole. The plane is used only when the rim
shows it to be **one** plane within the rim's own scatter:

* the rim surrounds the hole: its pixels fall in at least :data:`MIN_SECTORS` of the
  :data:`SECTORS` directions seen from the hole's centroid (a hole at the view's edge, or one
  seen from one side only, would be extrapolated, not filled);
* every direction agrees: the median residual of each sector is within the robust scatter
  (1.4826·MAD) of all the rim's residuals. A rim that spans two surfaces (an occluding edge
  through the hole) leaves the minority surface's sectors off by the step between them; a
  curved rim leaves opposite sectors off with opposite signs;
* the plane explains the rim down to its local scatter: split into :data:`CELL_PX` cells
  (more than twice the stereo's reach, :attr:`ocfn.refine.RefineParams.reach_px`, so a cell's
  own scatter holds the stereo's spatially correlated noise), the residuals' part that varies
  from cell to cell is no larger than their part within the cells: ``s ≤ √2·s_within``
  (``s²  = s_within² + s_between²``). On the virtual rig's planar holes the ratio is
  1.0–1.4; on Middlebury's hole networks that reach several surfaces it is 4–26;
* inside the hole the plane stays within the depths its rim spans, widened by three of that
  scatter; beyond (an extrapolation toward an open side) the pixel keeps the prior.

Everything here comes from the stereo map itself; nothing is fitted to a ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ocfn.robust import huber_irls, mad_scale

__all__ = ["CELL_PX", "MAX_SCATTER_RATIO", "MIN_PLANE_FILL_PX", "MIN_SECTORS", "RIM_PX",
           "SECTORS", "PlaneFill", "rim_plane_fill"]

#: the smallest hole the pipeline fills with a plane: the paper's cleaning size (200 px)
MIN_PLANE_FILL_PX = 200
#: a hole's rim: a band of stereo pixels this many px wide around it
RIM_PX = 6
#: the directions around a hole's centroid the rim is split into
SECTORS = 8
#: the rim must hold pixels in at least this many directions (it surrounds the hole)
MIN_SECTORS = 6
#: a direction counts when it holds at least this many rim pixels
MIN_SECTOR_PX = 20
#: the plane is fitted to at most this many rim pixels (an even subsample of a longer rim)
MAX_FIT_PX = 4000
#: the side of the cells the rim's local scatter is taken in, px
CELL_PX = 32
#: a cell counts for the local scatter when it holds at least this many rim pixels
MIN_CELL_PX = 10
#: the largest ratio of the rim's scatter about the plane to its scatter within the cells
MAX_SCATTER_RATIO = float(np.sqrt(2.0))


@dataclass(frozen=True)
class PlaneFill:
    """Output of :func:`rim_plane_fill`.

    ``depth`` (H, W) float32 mm, the rim plane's depth in the filled pixels, NaN elsewhere;
    ``holes`` the holes considered (at least the minimum area), ``filled`` how many were filled.
    """

    depth: np.ndarray
    holes: int
    filled: int

    @property
    def fraction(self) -> float:
        """The share of the view's pixels that the rim planes fill."""
        return float(np.isfinite(self.depth).mean())


def _rim_plane(xs: np.ndarray, ys: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Huber IRLS fit of ``1/Z = a·x + b·y + c`` over the rim (coordinates centred by caller).

    Each weighted least-squares step solves its 3 × 3 normal equations: the coordinates are
    centred and at most a few hundred px, so they are well conditioned, and a few hundred holes
    cost a few milliseconds instead of one SVD each.
    """
    design = np.column_stack([xs, ys, np.ones_like(xs)])
    target = 1.0 / depth

    def solve(weights: np.ndarray) -> np.ndarray:
        weighted = design * weights[:, None]
        return np.linalg.solve(weighted.T @ design, weighted.T @ target)

    return huber_irls(solve, lambda c: target - design @ c, solve(np.ones_like(target)),
                      iterations=8, centred=False, rtol=1e-9, floor=1e-12)


def _group_medians(groups: np.ndarray, values: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each group's median, as ``np.median`` gives it, from one sort of all the values.

    Returns the group ids, their sizes, their medians, and each value's group index into them.
    """
    order = np.lexsort((values, groups))
    ordered_groups, ordered = groups[order], values[order]
    starts = np.flatnonzero(np.r_[True, ordered_groups[1:] != ordered_groups[:-1]])
    sizes = np.diff(np.r_[starts, ordered.size])
    medians = 0.5 * (ordered[starts + (sizes - 1) // 2] + ordered[starts + sizes // 2])
    index = np.empty(values.size, dtype=np.int64)
    index[order] = np.repeat(np.arange(starts.size), sizes)
    return ordered_groups[starts], sizes, medians, index


def _within_cells(residual: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> float:
    """The robust scatter of the residuals about their own cell's median (:data:`CELL_PX`)."""
    key = (ys // CELL_PX) * (int(xs.max()) // CELL_PX + 1) + xs // CELL_PX
    _, sizes, medians, index = _group_medians(key, residual)
    counted = sizes[index] >= MIN_CELL_PX
    if not counted.any():
        return 0.0
    return mad_scale(residual[counted] - medians[index[counted]], centred=False)


def rim_plane_fill(stereo_depth: np.ndarray, *, min_area_px: int = MIN_PLANE_FILL_PX,
                   inner_px: int = 0, width_px: int = RIM_PX) -> PlaneFill:
    """Fill each hole of the stereo depth whose rim is one plane with that plane.

    Parameters
    ----------
    stereo_depth : ndarray, shape (H, W), float32, mm
        The cleaned stereo depth ``D_abs``, NaN where none.
    min_area_px : int
        Holes smaller than this are left alone (4-connected hole pixels).
    inner_px, width_px : int
        The rim: the stereo pixels more than ``inner_px`` and at most ``inner_px + width_px``
        from the hole (Euclidean distance, px).

    Returns
    -------
    PlaneFill
        NaN except in the filled holes' pixels (module docstring for the tests a rim passes).
    """
    stereo_depth = np.asarray(stereo_depth, dtype=np.float32)
    valid = np.isfinite(stereo_depth)
    out = np.full(stereo_depth.shape, np.nan, dtype=np.float32)
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(
        (~valid).astype(np.uint8), connectivity=4)
    height, width = valid.shape
    reach = int(inner_px) + int(width_px)
    large = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= min_area_px) + 1
    filled = 0
    for label in large:
        x, y, w, h, _ = (int(v) for v in stats[label])
        x0, y0 = max(x - reach, 0), max(y - reach, 0)
        x1, y1 = min(x + w + reach, width), min(y + h + reach, height)
        hole = labels[y0:y1, x0:x1] == label
        distance = cv2.distanceTransform((~hole).astype(np.uint8), cv2.DIST_L2, 3)
        rim = (distance > inner_px) & (distance <= reach) & valid[y0:y1, x0:x1]
        ry, rx = np.nonzero(rim)
        if rx.size < MIN_SECTORS * MIN_SECTOR_PX:
            continue
        cx, cy = float(centroids[label][0]) - x0, float(centroids[label][1]) - y0
        z = stereo_depth[y0:y1, x0:x1][rim].astype(np.float64)
        step = -(-rx.size // MAX_FIT_PX)
        try:
            coef = _rim_plane(rx[::step] - cx, ry[::step] - cy, z[::step])
        except np.linalg.LinAlgError:  # a degenerate rim (all on one line) fixes no plane
            continue
        inverse = coef[0] * (rx - cx) + coef[1] * (ry - cy) + coef[2]
        if np.any(inverse <= 0):
            continue
        residual = z - 1.0 / inverse
        scatter = mad_scale(residual, centred=False)
        sector = (np.floor((np.arctan2(ry - cy, rx - cx) + np.pi) / (2 * np.pi) * SECTORS)
                  .astype(np.int64) % SECTORS)
        _, counts, sector_medians, _ = _group_medians(sector, residual)
        medians = sector_medians[counts >= MIN_SECTOR_PX]
        if medians.size < MIN_SECTORS or float(np.abs(medians).max()) > scatter:
            continue
        within = _within_cells(residual, rx, ry)
        if not within > 0 or scatter > MAX_SCATTER_RATIO * within:
            continue
        rows, cols = np.ogrid[0:y1 - y0, 0:x1 - x0]
        inside = coef[0] * (cols - cx) + coef[1] * (rows - cy) + coef[2]
        with np.errstate(divide="ignore"):
            plane = np.where(inside > 0, 1.0 / inside, np.inf).astype(np.float32)
        lo, hi = float(z.min()) - 3.0 * scatter, float(z.max()) + 3.0 * scatter
        keep = hole & (plane >= lo) & (plane <= hi)
        if keep.any():
            np.copyto(out[y0:y1, x0:x1], plane, where=keep)
            filled += 1
    return PlaneFill(depth=out, holes=int(large.size), filled=filled)
