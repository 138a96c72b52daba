"""What a region's budget needs beyond its plane fit: sensitivities and the stereo reference.

Each is measured on the run's own depth maps, never on the truth: how far the centre depth moves
when the trimming threshold changes (:func:`trim_sensitivity`), how far the region's inner
part sits from the plane its outline pulls (:func:`edge_sensitivity`), and the stereo plane of
a fused region (:func:`stereo_reference`). :func:`on_centre_ray` evaluates any plane on the
viewing ray through a fit's centre pixel, so every comparison is of the same quantity.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from inspection.analysis.fitting import trimmed_plane_fit
from ocfn.refine.params import RefineParams


def on_centre_ray(truth_fit: Any, fit: Any, where: Any, P1: np.ndarray) -> float | None:
    """Depth of the truth's plane on the viewing ray through the measured fit's centre pixel.

    The plane coefficients are in camera coordinates (``Z = c0 + c1·X + c2·Y``, whatever the
    crop); the centre pixel is in the crop of ``where`` (``crop_to_region``).
    """
    from inspection.analysis.fitting import crop_to_region

    _, _, shifted = crop_to_region(shape_probe(where), where, P1)
    u, v = fit.center_px
    a = (u - shifted[0, 2]) / shifted[0, 0]
    b = (v - shifted[1, 2]) / shifted[1, 1]
    c0, c1, c2 = truth_fit.coefficients
    denominator = 1.0 - c1 * a - c2 * b
    return float(c0 / denominator) if abs(denominator) > 1e-9 else None


#: the trimming thresholds the centre depth's sensitivity is taken between (× trim_sigma)
TRIM_FACTORS = (0.75, 1.5)


def trim_sensitivity(maps: list[np.ndarray], fits: list[Any], where: Any, P1: np.ndarray,
                      robust: bool, trim_sigma: float,
                      measured: list[np.ndarray] | None = None) -> float | None:
    """How far the centre depth moves when the trimming threshold changes, µm.

    The largest |change| of the first measured frame's centre depth, on the same centre ray,
    when ``trim_sigma`` is scaled by each of :data:`TRIM_FACTORS` (the threshold is a choice;
    with a one-sided tail of mismatches the trimmed plane's position depends on it).
    ``measured``: each frame's measured pixels on a fused map, as the fits used them.
    """
    for k, (depth, fit) in enumerate(zip(maps, fits, strict=True)):
        if fit is None:
            continue
        moves = []
        for factor in TRIM_FACTORS:
            other = safe_fit(depth, where, P1, robust, trim_sigma * factor,
                             None if measured is None else measured[k])
            if other is not None:
                value = on_centre_ray(other, fit, where, P1)
                if value is not None:
                    moves.append(abs(value - float(fit.center_depth_mm)) * 1000.0)
        return max(moves) if moves else None
    return None


#: how far (px) a region is eroded for its edge sensitivity: the stereo's reach from the
#: method (:attr:`ocfn.refine.RefineParams.reach_px` with the defaults: 14 px), within which
#: an outline's pixels are matched on views that mix the two surfaces
EDGE_ERODE_PX = RefineParams().reach_px
#: narrower bands tried, in turn, where the region has no inner part beyond the full reach
EDGE_RADII_PX = (EDGE_ERODE_PX, 8, 4, 2)


def edge_sensitivity(maps: list[np.ndarray], fits: list[Any], mask: np.ndarray,
                      P1: np.ndarray, robust: bool, trim_sigma: float) -> dict[str, Any]:
    """How far the region's inner part sits from the fitted plane (its edge pixels' pull), µm.

    The pixels within :data:`EDGE_ERODE_PX` of the region's outline are where a matching
    window straddles the outline and reads between two surfaces. With them left out and the
    plane's tilt kept, the depth moves by the mean residual of the inner pixels (positive:
    behind the plane), along the viewing ray (÷ the normal's z). Averaged over the frames,
    ``edge_sensitivity_um`` (signed); ``edge_kept`` is the inner share of the fit's pixels
    (the noise alone moves the inner mean by about ``u_noise·√(1/kept − 1)``). A region with
    no inner part beyond the full reach (≥ 16 px and 10 % of its pixels) is tried with the
    narrower bands of :data:`EDGE_RADII_PX`; ``edge_erode_px`` is the band used. The view's
    border is no outline.
    """
    import cv2

    ys, xs = np.nonzero(mask)
    good = [f for f in fits if f is not None]
    if xs.size == 0 or not good:
        return {"edge_sensitivity_um": None}
    x0, y0 = int(xs.min()), int(ys.min())
    h, w = good[0].residual_um.shape
    pad = EDGE_ERODE_PX + 1  # the view's border is no outline: pad the region beyond it
    crop = np.pad(mask, pad, constant_values=True)[y0:y0 + h + 2 * pad, x0:x0 + w + 2 * pad]
    distance = cv2.distanceTransform(crop.astype(np.uint8), cv2.DIST_L2, 5)[pad:-pad, pad:-pad]
    for radius in EDGE_RADII_PX:  # a narrow region: the widest band that leaves an inner part
        inner = distance > radius
        used = np.isfinite(good[0].residual_um)
        if (used & inner).sum() >= max(16, 0.1 * used.sum()):
            break
    else:
        return {"edge_sensitivity_um": None}
    moves, kept = [], []
    for fit in good:
        used = np.isfinite(fit.residual_um)
        inside = used & inner
        if inside.sum() < 16 or inside.sum() == used.sum():
            continue
        nz = abs(float(fit.normal[2])) or 1.0
        moves.append(float(np.mean(fit.residual_um[inside])) / nz)
        kept.append(float(inside.sum()) / float(used.sum()))
    if not moves:
        return {"edge_sensitivity_um": None}
    return {"edge_sensitivity_um": float(np.mean(moves)), "edge_kept": float(np.mean(kept)),
            "edge_erode_px": radius}


def used_pixels(fit: Any, where: Any, shape: tuple[int, int]) -> np.ndarray:
    """The full-size mask of the pixels a fit used (finite residuals, its crop placed back)."""
    out = np.zeros(shape, dtype=bool)
    if isinstance(where, np.ndarray):
        ys, xs = np.nonzero(where)
        if xs.size == 0:
            return out
        x, y = int(xs.min()), int(ys.min())
    else:
        x, y = (int(round(float(v))) for v in where[:2])
    used = np.isfinite(fit.residual_um)
    h, w = used.shape
    out[y:y + h, x:x + w] = used[:shape[0] - y, :shape[1] - x]
    return out


def measured_only(fit: Any, measured: np.ndarray, where: Any, P1: np.ndarray) -> Any:
    """A fused map's fit with its residual statistics restricted to the measured pixels.

    A fused depth map holds measured pixels (those with a stereo depth, where the fusion's snap
    keeps the stereo) and filled ones (eq. 8 in the holes, or a rim's plane). The filled pixels
    shape the fitted plane, but they are smooth functions of the stereo around them, not
    measurements: their residuals would shrink the region's noise, its RMS and peak to valley,
    and swell its count of independent samples. The fit is kept as it is; ``residual_um`` is set
    to NaN outside ``measured`` (H, W bool: where the frame's stereo depth is finite), and
    ``rms_um``, ``ptv_um`` and ``n_px`` are recomputed over what remains (NaN, NaN and 0 when
    nothing does).
    """
    from dataclasses import replace

    from inspection.analysis.fitting import crop_to_region

    crop, _, _ = crop_to_region(np.asarray(measured, dtype=bool), where, P1)
    residual = np.where(crop, fit.residual_um, np.nan).astype(np.float32)
    values = residual[np.isfinite(residual)].astype(np.float64)
    if values.size == 0:
        return replace(fit, residual_um=residual, rms_um=float("nan"), ptv_um=float("nan"),
                       n_px=0)
    return replace(fit, residual_um=residual, rms_um=float(np.sqrt(np.mean(values ** 2))),
                   ptv_um=float(values.max() - values.min()), n_px=int(values.size))


def stereo_reference(maps: list[np.ndarray], where: Any, P1: np.ndarray, robust: bool,
               trim_sigma: float, fit: Any) -> dict[str, Any]:
    """The stereo plane of a region on the measured plane's centre ray, and its pixel share."""
    from ocfn.measure import region_mask

    inside = region_mask(maps[0].shape, where)
    share = float(np.isfinite(maps[0][inside]).mean()) if inside.any() else 0.0
    depths = []
    for depth in maps:
        ref = safe_fit(depth, where, P1, robust, trim_sigma)
        if ref is not None:
            value = on_centre_ray(ref, fit, where, P1)
            if value is not None:
                depths.append(value)
    return {"stereo_depth_mm": float(np.mean(depths)) if depths else None,
            "stereo_share": share}


def shape_probe(where: Any) -> np.ndarray:
    """An array as large as ``where`` needs (crop_to_region only reads its shape for boxes)."""
    if isinstance(where, np.ndarray):
        return np.zeros(where.shape, dtype=np.float32)
    x, y, w, h = (int(round(float(v))) for v in where)
    return np.zeros((y + h, x + w), dtype=np.float32)


def safe_fit(depth: np.ndarray, where: Any, P1: np.ndarray, robust: bool,
             trim_sigma: float, measured: np.ndarray | None = None) -> Any:
    """:func:`trimmed_plane_fit`, or None where the region cannot be fitted."""
    from ocfn.errors import OcfnError

    try:
        return trimmed_plane_fit(depth, where, P1=P1, robust=robust, trim_sigma=trim_sigma,
                                 measured=measured)
    except (OcfnError, ValueError):
        return None


__all__ = ["EDGE_ERODE_PX", "EDGE_RADII_PX", "TRIM_FACTORS", "edge_sensitivity", "on_centre_ray",
           "safe_fit",
           "shape_probe", "stereo_reference", "trim_sensitivity", "used_pixels"]
