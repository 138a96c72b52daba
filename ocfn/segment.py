"""Automatic segmentation of a depth map into planar regions (RANSAC peeling).

Repeatedly: find the plane that most of the remaining 3D points lie on (RANSAC over an even
random subsample, then a least-squares refit on its inliers), take every remaining pixel within
``tolerance_mm`` of it, split those pixels into 4-connected components, keep each component of
at least ``min_px`` pixels as a region (fitted again with a robust plane fit), and remove all of
them from the remaining points. Surfaces at different depths (cards 10 mm apart in front of a
background) fall into different planes; pieces of one plane that do not touch become separate
regions; the smooth ramps that hole filling leaves across depth steps fit no plane and are left
out. Regions are returned largest first.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import cv2
import numpy as np

from ocfn.errors import FrameError
from ocfn.planes import PlaneFit, back_project, fit_plane, intrinsics, mask_bbox

__all__ = ["PlaneRegion", "estimate_noise_mm", "segment_planes"]

log = logging.getLogger(__name__)

#: a region is planar when its RMS residual is at most this fraction of the tolerance (points
#: spread evenly over ±tolerance give 0.58); choose tolerance_mm >= 3.5 × the depth noise
_PLANAR_RMS = 0.35
#: RANSAC draws the three points of a hypothesis within this many (working-grid) pixels
_LOCAL_RADIUS_PX = 12


@dataclass(frozen=True)
class PlaneRegion:
    """One planar region: ``mask`` (H, W) bool, ``bbox`` (x, y, w, h) px, its ``fit``."""

    mask: np.ndarray
    bbox: tuple[int, int, int, int]
    fit: PlaneFit

    @property
    def n_px(self) -> int:
        """Pixels in the region."""
        return int(np.count_nonzero(self.mask))


def _local_triplets(
    remaining: np.ndarray, candidates: np.ndarray, rng: np.random.Generator, count: int, radius: int
) -> np.ndarray:
    """``count`` pixel triplets (flat indices) of ``remaining``, each within ``radius`` px.

    Three points drawn close together usually lie on one surface, so a narrow strip of a card
    gets hypotheses as often as a wide background does (NAPSAC-style sampling).
    """
    height, width = remaining.shape
    base = rng.choice(candidates, size=count)
    row, col = np.divmod(base, width)
    offsets = rng.integers(-radius, radius + 1, size=(count, 2, 2))
    rows = np.clip(row[:, None] + offsets[..., 0], 0, height - 1)
    cols = np.clip(col[:, None] + offsets[..., 1], 0, width - 1)
    others = rows * width + cols
    usable = remaining.ravel()[others].all(axis=1) & (others != base[:, None]).all(axis=1)
    usable &= others[:, 0] != others[:, 1]
    return np.column_stack([base, others])[usable]


def _ransac_plane(points: np.ndarray, triplets: np.ndarray, tolerance: float) -> np.ndarray | None:
    """Best plane ``(n, d)`` (``n·p = d``) through one of ``triplets`` (K, 3, 3), scored on
    ``points`` (S, 3) and refined on its inliers."""
    if triplets.shape[0] == 0:
        return None
    p0, p1, p2 = triplets[:, 0], triplets[:, 1], triplets[:, 2]
    normals = np.cross(p1 - p0, p2 - p0)
    lengths = np.linalg.norm(normals, axis=1)
    usable = lengths > 1e-9
    if not usable.any():
        return None
    normals = normals[usable] / lengths[usable, None]
    offsets = np.einsum("ij,ij->i", normals, p0[usable])
    distances = np.abs(points @ normals.T - offsets[None, :])
    best = int(np.argmax((distances < tolerance).sum(axis=0)))
    plane = np.append(normals[best], offsets[best])
    # local optimisation: refit on the inliers until they stop changing (a 3-point hypothesis
    # can be tilted enough to cut through neighbouring surfaces)
    previous = None
    for _ in range(5):
        inside = np.abs(points @ plane[:3] - plane[3]) < tolerance
        if inside.sum() < 3:
            return None
        if previous is not None and np.array_equal(inside, previous):
            break
        previous = inside
        inliers = points[inside]
        centre = inliers.mean(axis=0)
        _, _, vt = np.linalg.svd(inliers - centre, full_matrices=False)
        plane = np.append(vt[2], vt[2] @ centre)
    return plane


def _coplanar(a: PlaneRegion, b: PlaneRegion, cloud: np.ndarray, tolerance: float) -> bool:
    """Whether two regions touch and each one's points lie on the other's plane."""
    ax, ay, aw, ah = a.bbox
    bx, by, bw, bh = b.bbox
    left, top = max(ax, bx) - 1, max(ay, by) - 1
    right, bottom = min(ax + aw, bx + bw) + 1, min(ay + ah, by + bh) + 1
    if right <= left or bottom <= top:
        return False
    top, left = max(top, 0), max(left, 0)
    crop = np.ascontiguousarray(a.mask[top:bottom, left:right]).view(np.uint8)
    grown = cv2.dilate(crop, np.ones((3, 3), np.uint8)).view(bool)
    if not (grown & b.mask[top:bottom, left:right]).any():
        return False
    for source, target in ((a, b), (b, a)):
        c0, c1, c2 = source.fit.coefficients
        points = cloud[target.mask]
        distance = np.abs(points[:, 2] - (c0 + c1 * points[:, 0] + c2 * points[:, 1]))
        distance /= np.sqrt(1.0 + c1 * c1 + c2 * c2)
        if float(np.median(distance)) > 0.5 * tolerance:
            return False
    return True


def estimate_noise_mm(depth: np.ndarray) -> float:
    """Robust depth noise (mm) from horizontal neighbour differences: 1.4826·MAD / √2."""
    diff = np.abs(depth[:, 1:] - depth[:, :-1])
    diff = diff[np.isfinite(diff)]
    if diff.size == 0:
        return 0.0
    return float(1.4826 * np.median(diff) / np.sqrt(2.0))


def segment_planes(
    depth: np.ndarray,
    *,
    P1: np.ndarray,
    tolerance_mm: float | None = None,
    min_px: int = 2000,
    max_tilt_deg: float = 60.0,
    max_planes: int = 20,
    work_px: int = 250_000,
    sample: int = 3000,
    hypotheses: int = 200,
    seed: int = 0,
) -> list[PlaneRegion]:
    """Split a depth map into planar regions, largest first.

    Parameters
    ----------
    depth : ndarray, shape (H, W), float32, mm
        Depth in the rectified left view; NaN where unmeasured.
    P1 : ndarray, shape (3, 4)
        The rectified left projection.
    tolerance_mm : float, optional
        Largest distance of a pixel's 3D point from a plane that still belongs to it. Default:
        ``max(1, 4 × the estimated depth noise)`` (:func:`estimate_noise_mm`).
    min_px : int
        Smallest region kept, px (of the full map).
    max_tilt_deg : float
        Planes steeper than this to the image plane are dropped (the ramps that hole filling
        leaves across depth steps look like very steep planes).
    max_planes : int
        Most planes peeled off (each may yield several regions).
    work_px : int
        The peeling runs on every k-th pixel so that about this many pixels remain; the final
        masks are refined and the planes refitted at full resolution.
    sample, hypotheses : int
        RANSAC subsample size and number of 3-point hypotheses per plane.
    seed : int
        Seed of the RANSAC sampling (the result is deterministic).

    Returns
    -------
    list of PlaneRegion
    """
    began = time.perf_counter()
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise FrameError(f"depth must be a 2-D map, got shape {depth.shape}")
    if tolerance_mm is None:
        tolerance_mm = max(1.0, 4.0 * estimate_noise_mm(depth))
    if not tolerance_mm > 0:
        raise FrameError(f"tolerance_mm must be > 0, got {tolerance_mm}")
    if min_px < 3:
        raise FrameError(f"min_px must be >= 3, got {min_px}")
    if not 0 < max_tilt_deg <= 90:
        raise FrameError(f"max_tilt_deg must be in (0, 90], got {max_tilt_deg}")
    fx, fy, cx, cy = intrinsics(P1)
    step = max(1, int(np.ceil(np.sqrt(depth.size / max(work_px, 1)))))
    small = np.ascontiguousarray(depth[::step, ::step])
    P1_small = np.array(
        [[fx / step, 0, cx / step, 0], [0, fy / step, cy / step, 0], [0, 0, 1, 0]], dtype=float
    )
    min_small = max(3, int(np.ceil(min_px / step**2)))
    height, width = small.shape
    rng = np.random.default_rng(seed)
    valid = np.isfinite(small)
    vv, uu = np.mgrid[0:height, 0:width]
    z = np.where(valid, small, 0.0).astype(np.float64)
    x, y = back_project(uu, vv, z, P1_small)
    cloud = np.stack([x, y, z], axis=-1)
    remaining = valid.copy()
    regions: list[PlaneRegion] = []
    max_slope = np.tan(np.radians(max_tilt_deg))
    misses = 0
    for _ in range(max_planes):
        candidates = np.flatnonzero(remaining)
        if candidates.size < min_small:
            break
        chosen = rng.choice(candidates, size=min(sample, candidates.size), replace=False)
        flat_cloud = cloud.reshape(-1, 3)
        picks = _local_triplets(remaining, candidates, rng, hypotheses, radius=_LOCAL_RADIUS_PX)
        plane = _ransac_plane(flat_cloud[chosen], flat_cloud[picks], tolerance_mm)
        if plane is None:
            break
        distance = np.abs(cloud @ plane[:3] - plane[3])
        members = remaining & (distance < tolerance_mm)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(
            members.view(np.uint8), connectivity=4
        )
        found = False
        for label in range(1, count):
            if stats[label, cv2.CC_STAT_AREA] < min_small:
                continue
            seed_mask = (labels == label) & remaining
            if np.count_nonzero(seed_mask) < min_small:
                continue
            region = _grow(small, seed_mask, remaining, cloud, tolerance_mm, P1_small)
            _, c1, c2 = region.fit.coefficients
            if region.fit.rms_um > _PLANAR_RMS * 1000.0 * tolerance_mm:
                continue  # e.g. strips of two surfaces cut by one tilted plane
            if np.hypot(c1, c2) > max_slope:
                remaining &= ~region.mask  # a ramp across a depth step, not a surface
                continue
            regions.append(region)
            remaining &= ~region.mask
            found = True
        if not found:  # nothing planar here: drop these points so the next round moves on
            remaining &= ~members
        misses = 0 if found else misses + 1
        if misses >= 3:
            break
    # pieces of one surface peeled in different rounds: merge those that touch and agree
    pending = sorted(regions, key=lambda region: region.n_px, reverse=True)
    done: list[PlaneRegion] = []
    while pending:
        current = pending.pop(0)
        for i, other in enumerate(pending):
            if _coplanar(current, other, cloud, tolerance_mm):
                del pending[i]
                merged = _region(small, current.mask | other.mask, P1_small)
                pending.insert(0, merged)
                break
        else:
            done.append(current)
    # back to full resolution: each coarse pixel stands for a step×step block; keep the pixels of
    # the block that lie on the plane, then refit there
    full: list[PlaneRegion] = []
    rows_full, cols_full = depth.shape
    for region in done:
        block = np.repeat(np.repeat(region.mask, step, axis=0), step, axis=1)
        block = block[:rows_full, :cols_full]
        vv, uu = np.nonzero(block & np.isfinite(depth))
        zz = depth[vv, uu].astype(np.float64)
        xx, yy = back_project(uu.astype(np.float64), vv.astype(np.float64), zz, P1)
        c0, c1, c2 = region.fit.coefficients
        near = np.abs(zz - (c0 + c1 * xx + c2 * yy)) / np.sqrt(1 + c1 * c1 + c2 * c2)
        mask = np.zeros(depth.shape, dtype=bool)
        keep = near < tolerance_mm
        mask[vv[keep], uu[keep]] = True
        if np.count_nonzero(mask) >= min_px:
            full.append(_region(depth, mask, P1))
    full.sort(key=lambda region: region.n_px, reverse=True)
    log.debug("segment_planes: %d region(s) on a %dx%d px map in %.3f s", len(full),
              depth.shape[1], depth.shape[0], time.perf_counter() - began)
    return full


def _plane_distance(cloud: np.ndarray, fit: PlaneFit) -> np.ndarray:
    """Perpendicular distance (mm) of every point of ``cloud`` (H, W, 3) from a fitted plane."""
    c0, c1, c2 = fit.coefficients
    distance = np.abs(cloud[..., 2] - (c0 + c1 * cloud[..., 0] + c2 * cloud[..., 1]))
    return distance / np.sqrt(1.0 + c1 * c1 + c2 * c2)


def _grow(depth: np.ndarray, seed_mask: np.ndarray, remaining: np.ndarray, cloud: np.ndarray,
          tolerance: float, P1: np.ndarray) -> PlaneRegion:
    """The connected pixels of ``remaining`` within ``tolerance`` of the seed's refitted plane."""
    seed = fit_plane(depth, seed_mask, P1=P1, robust=True)
    near = remaining & (_plane_distance(cloud, seed) < tolerance)
    near |= seed_mask
    _, labels = cv2.connectedComponents(near.view(np.uint8), connectivity=4)
    touched = np.unique(labels[seed_mask])
    mask = np.isin(labels, touched[touched > 0])
    return _region(depth, mask, P1)


def _region(depth: np.ndarray, mask: np.ndarray, P1: np.ndarray) -> PlaneRegion:
    return PlaneRegion(mask=mask, bbox=mask_bbox(mask), fit=fit_plane(depth, mask, P1=P1,
                                                                        robust=True))
