"""Plane fits that survive gross outliers, and plane segmentation of a noisy depth map.

Stereo depth on weakly textured surfaces (the white face of a card) has a heavy, one-sided tail
of mismatches: a least-squares or Huber plane is pulled by it. :func:`trimmed_plane_fit` starts
from the pixels near the region's median depth (the mode), fits a plane with
``ocfn.measure.fit_plane`` and keeps only the pixels within ``trim_sigma`` robust standard
deviations of it, a few times over (trimmed least squares).

:func:`find_planes` runs ``ocfn.measure.segment_planes`` on a block-median reduction of the
depth map: the median of each ``f x f`` block removes isolated mismatches and makes the RANSAC
peeling ``f²`` times cheaper; the masks are scaled back to full resolution.
:func:`find_layers` finds frontal objects by the peaks of the depth histogram instead, which
works where a noisy fused depth is too far from planar for RANSAC with a tight tolerance.
"""

from __future__ import annotations

import warnings

import numpy as np


def crop_to_region(depth: np.ndarray, region, P1: np.ndarray):
    """The smallest crop of ``depth`` holding ``region``, the region in it, and its ``P1``.

    A plane fitted to the crop through the shifted projection is the same plane (the same 3D
    points), at a fraction of the cost of masking the whole map.
    """
    if isinstance(region, np.ndarray):
        ys, xs = np.nonzero(region)
        if xs.size == 0:
            return depth, region, P1
        x, y = int(xs.min()), int(ys.min())
        w, h = int(xs.max()) - x + 1, int(ys.max()) - y + 1
        inner = region[y:y + h, x:x + w]
    else:
        x, y, w, h = (int(round(float(v))) for v in region)
        if x < 0 or y < 0 or w <= 0 or h <= 0 or x + w > depth.shape[1] \
                or y + h > depth.shape[0]:
            return depth, region, P1  # let fit_plane report the bad box
        inner = (0, 0, w, h)
    shifted = np.array(P1, dtype=np.float64)
    shifted[0, 2] -= x
    shifted[1, 2] -= y
    return depth[y:y + h, x:x + w], inner, shifted


def trimmed_plane_fit(depth: np.ndarray, region, *, P1: np.ndarray, robust: bool = True,
                      trim_sigma: float = 3.0, iterations: int = 4,
                      measured: np.ndarray | None = None):
    """A plane fit to the inliers of a region (trimmed least squares around the mode).

    Parameters
    ----------
    depth : ndarray, shape (H, W), float32, mm
    region : ndarray (H, W) bool or (x, y, w, h)
    P1 : ndarray, shape (3, 4)
    robust : bool
        Huber weights inside each fit (``ocfn.measure.fit_plane``).
    trim_sigma : float
        Pixels farther than ``trim_sigma`` robust sigmas (1.4826 MAD) from the plane are dropped;
        0 turns trimming off (a single ``fit_plane``).
    iterations : int
        Most trimming rounds (stops early when the inlier set no longer changes).
    measured : ndarray (H, W) bool, optional
        On a fused map, the pixels that hold a measurement (a stereo depth): the robust sigmas
        of the trimming and of the Huber weights are taken over them alone (over all pixels
        when fewer than 16 are in the region), so that filled pixels, which lie smoothly on the
        plane, do not tighten either until it drops the measurements. Default: every pixel.

    Returns
    -------
    ocfn.measure.PlaneFit
        The fit on the final inliers (``n_px`` counts them), computed on the region's crop
        (:func:`crop_to_region`): ``center_px`` and ``residual_um`` refer to the crop.
    """
    from ocfn.errors import FrameError
    from ocfn.measure import back_project, fit_plane, region_mask

    if trim_sigma < 0:
        raise ValueError(f"trim_sigma must be >= 0, got {trim_sigma}")
    # the measured pixels in the region's crop (the crop depends on the region alone)
    scored_map = None if measured is None else crop_to_region(
        np.asarray(measured, dtype=bool), region, P1)[0]
    depth, region_in_crop, P1 = crop_to_region(np.asarray(depth), region, P1)
    if trim_sigma == 0:
        return fit_plane(depth, region_in_crop, P1=P1, robust=robust, scored=scored_map)
    mask = region_mask(depth.shape, region_in_crop) & np.isfinite(depth)
    v, u = np.nonzero(mask)
    if u.size < 3:
        raise FrameError(f"region holds {u.size} measured pixels; a plane needs at least 3")
    z = depth[v, u].astype(np.float64)
    scored = np.ones(z.shape, dtype=bool)  # the pixels whose residuals set the trim's sigma
    if scored_map is not None and np.count_nonzero(scored_map[v, u]) >= 16:
        scored = scored_map[v, u]
    median = float(np.median(z[scored]))
    spread = max(1.4826 * float(np.median(np.abs(z[scored] - median))), 1e-3)
    keep = np.abs(z - median) <= trim_sigma * spread
    x, y = back_project(u.astype(np.float64), v.astype(np.float64), z, P1)
    fit = None
    for _ in range(iterations):
        if keep.sum() < 3:
            break
        use = np.zeros(depth.shape, dtype=bool)
        use[v[keep], u[keep]] = True
        fit = fit_plane(depth, use, P1=P1, robust=robust, scored=scored_map)
        c0, c1, c2 = fit.coefficients
        residual = z - (c0 + c1 * x + c2 * y)
        judged = keep & scored if np.count_nonzero(keep & scored) >= 16 else keep
        sigma = max(1.4826 * float(np.median(np.abs(residual[judged]))), 1e-4)
        new = np.abs(residual) <= trim_sigma * sigma
        if np.array_equal(new, keep):
            break
        keep = new
    if fit is None:
        return fit_plane(depth, region_in_crop, P1=P1, robust=robust, scored=scored_map)
    return fit


def block_median(depth: np.ndarray, factor: int) -> np.ndarray:
    """The NaN-aware median of each ``factor x factor`` block, float32, shape (H//f, W//f)."""
    if factor < 1:
        raise ValueError(f"factor must be >= 1, got {factor}")
    if factor == 1:
        return np.asarray(depth, dtype=np.float32)
    h, w = depth.shape[0] // factor, depth.shape[1] // factor
    blocks = (np.asarray(depth[:h * factor, :w * factor], dtype=np.float32)
              .reshape(h, factor, w, factor).transpose(0, 2, 1, 3).reshape(h, w, -1))
    with warnings.catch_warnings():  # all-NaN blocks stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(blocks, axis=2).astype(np.float32)


def scaled_projection(P1: np.ndarray, factor: int) -> np.ndarray:
    """``P1`` of the image reduced by ``factor`` (pixel centres kept consistent)."""
    P = np.array(P1, dtype=np.float64)
    P[0, 0] /= factor
    P[1, 1] /= factor
    P[0, 2] = (P[0, 2] + 0.5) / factor - 0.5
    P[1, 2] = (P[1, 2] + 0.5) / factor - 0.5
    return P


def find_planes(depth: np.ndarray, *, P1: np.ndarray, factor: int = 4,
                tolerance_mm: float = 2.0, min_area_px: int = 2000) -> list[dict]:
    """Planar regions of a depth map, largest first: ``mask`` (full size), ``bbox``, ``depth_mm``.

    Segmentation runs on :func:`block_median` (``factor``) with ``segment_planes``; each mask
    is scaled back with nearest-neighbour sampling.
    """
    import cv2

    from ocfn.measure import segment_planes

    small = block_median(depth, factor)
    planes = segment_planes(small, P1=scaled_projection(P1, factor), tolerance_mm=tolerance_mm,
                            min_px=max(3, int(min_area_px) // (factor * factor)))
    out = []
    height, width = depth.shape
    for plane in planes:
        mask = cv2.resize(plane.mask.astype(np.uint8), (small.shape[1] * factor,
                                                        small.shape[0] * factor),
                          interpolation=cv2.INTER_NEAREST).astype(bool)
        full = np.zeros((height, width), dtype=bool)
        full[:mask.shape[0], :mask.shape[1]] = mask
        ys, xs = np.nonzero(full)
        if xs.size < min_area_px:
            continue
        out.append({"mask": full, "depth_mm": float(plane.fit.center_depth_mm),
                    "bbox": (int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1),
                             int(ys.max() - ys.min() + 1))})
    out.sort(key=lambda p: -int(p["mask"].sum()))
    return out


def find_layers(depth: np.ndarray, *, bin_mm: float = 0.25, smooth_bins: float = 2.0,
                band_mm: float = 2.5, min_separation_mm: float = 3.0,
                min_prominence: float = 0.02, min_area_px: int = 2000) -> list[dict]:
    """Depth layers of a scene of roughly frontal objects (cards on a table), largest first.

    The histogram of the depth map (``bin_mm`` bins, Gaussian-smoothed over ``smooth_bins``) has
    one peak per object facing the camera, however poorly its stereo depth is planar. Each peak
    at least ``min_separation_mm`` from a higher one and with a prominence of at least
    ``min_prominence`` of the highest peak gives a layer: the pixels within ``band_mm`` of the
    peak, opened with a 5 x 5 square (isolated mismatches dropped), in connected pieces of at
    least ``min_area_px``. Returns ``mask``, ``bbox``, ``depth_mm`` (the peak) per layer.
    """
    import cv2
    from scipy.ndimage import gaussian_filter1d
    from scipy.signal import find_peaks

    from ocfn.measure import mask_bbox

    values = depth[np.isfinite(depth)]
    if values.size < min_area_px:
        return []
    lo, hi = float(np.floor(values.min())), float(np.ceil(values.max()))
    edges = np.arange(lo, hi + bin_mm, bin_mm)
    if edges.size < 3:
        edges = np.array([lo, lo + bin_mm, lo + 2 * bin_mm])
    counts, _ = np.histogram(values, edges)
    smooth = gaussian_filter1d(counts.astype(np.float64), smooth_bins)
    peaks, _ = find_peaks(smooth, prominence=min_prominence * smooth.max(),
                          distance=max(1, int(round(min_separation_mm / bin_mm))))
    finite = np.isfinite(depth)
    kernel = np.ones((5, 5), np.uint8)
    layers = []
    for peak in peaks:
        centre = float(edges[peak] + bin_mm / 2)
        band = finite & (np.abs(np.where(finite, depth, 0.0) - centre) <= band_mm)
        band = cv2.morphologyEx(band.astype(np.uint8), cv2.MORPH_OPEN, kernel)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(band, connectivity=4)
        keep = [i for i in range(1, count) if stats[i, cv2.CC_STAT_AREA] >= min_area_px]
        if not keep:
            continue
        mask = np.isin(labels, keep)
        layers.append({"mask": mask, "depth_mm": centre, "bbox": mask_bbox(mask)})
    layers.sort(key=lambda layer: -int(layer["mask"].sum()))
    return layers


__all__ = ["block_median", "crop_to_region", "find_layers", "find_planes", "scaled_projection",
           "trimmed_plane_fit"]
