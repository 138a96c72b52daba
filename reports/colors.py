"""Colour scales shared by every page: signed deviation (um) and depth (mm).

Deviation colours follow the QA convention of the report: green inside the tolerance band, warm
(yellow to red) above it, cool (cyan to blue) below it, grey where nothing was measured. The same
``scale_um`` is used on every page of one report, so equal colours mean equal deviations.
"""

from __future__ import annotations

import math

import numpy as np

UNMEASURED_RGB = (150, 150, 150)
#: anchor colours (RGB, 0-255) of the deviation scale
_GREEN_CENTRE = np.array([90, 190, 90], dtype=np.float64)
_GREEN_EDGE = np.array([30, 130, 50], dtype=np.float64)
_WARM = (np.array([255, 220, 40], dtype=np.float64), np.array([200, 20, 20], dtype=np.float64))
_COOL = (np.array([60, 220, 235], dtype=np.float64), np.array([25, 40, 180], dtype=np.float64))


def nice_ceiling(value: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^k that is >= ``value`` (``value`` > 0)."""
    if not math.isfinite(value) or value <= 0:
        return 1.0
    exponent = math.floor(math.log10(value))
    for mantissa in (1.0, 2.0, 2.5, 5.0, 10.0):
        candidate = mantissa * 10.0**exponent
        if candidate >= value * (1 - 1e-9):
            return candidate
    return 10.0 ** (exponent + 1)


def deviation_scale_um(deviations: list[np.ndarray], tolerances_um: list[float | None]) -> float:
    """One colour-scale half-width (um) for a whole report.

    It covers the 99.5th percentile of |deviation| over every map and twice the largest
    tolerance, rounded up to a round number, so a single outlier cannot wash out the maps.
    """
    finite = [np.abs(d[np.isfinite(d)]) for d in deviations]
    finite = [f for f in finite if f.size]
    spread = float(np.percentile(np.concatenate(finite), 99.5)) if finite else 0.0
    tol = max([t for t in tolerances_um if t is not None and t > 0] or [0.0])
    return nice_ceiling(max(spread, 2.0 * tol, 1.0))


def deviation_rgb(deviation_um: np.ndarray, *, tolerance_um: float | None,
                  scale_um: float) -> np.ndarray:
    """Colours of signed deviations.

    Parameters
    ----------
    deviation_um : ndarray, any shape, um; positive = above the plane (towards the camera);
        NaN = unmeasured
    tolerance_um : float or None
        Half-width of the green band; None or 0 = no band.
    scale_um : float
        Deviation at which the warm and cool ramps saturate (the same on every page).

    Returns
    -------
    rgb : ndarray, shape deviation_um.shape + (3,), uint8
    """
    if not scale_um > 0:
        raise ValueError(f"scale_um must be > 0, got {scale_um}")
    d = np.asarray(deviation_um, dtype=np.float64)
    tol = min(float(tolerance_um or 0.0), scale_um * 0.999)
    out = np.empty(d.shape + (3,), dtype=np.float64)
    out[...] = UNMEASURED_RGB
    finite = np.isfinite(d)
    a = np.abs(np.where(finite, d, 0.0))
    inside = finite & (a <= tol)
    if tol > 0:
        t = (a[inside] / tol)[:, None]
        out[inside] = _GREEN_CENTRE * (1 - t) + _GREEN_EDGE * t
    ramp = np.clip((a - tol) / (scale_um - tol), 0.0, 1.0)[..., None]
    for mask, (start, end) in ((finite & ~inside & (d > 0), _WARM),
                               (finite & ~inside & (d <= 0), _COOL)):
        out[mask] = start * (1 - ramp[mask]) + end * ramp[mask]
    return np.round(out).astype(np.uint8)


def depth_range_mm(*maps: np.ndarray) -> tuple[float, float]:
    """A common (low, high) depth range for several maps: their 1st to 99th percentiles."""
    values = [m[np.isfinite(m)] for m in maps if m is not None]
    values = [v for v in values if v.size]
    if not values:
        return 0.0, 1.0
    joined = np.concatenate(values)
    low, high = (float(v) for v in np.percentile(joined, [1, 99]))
    if high - low < 1e-6:
        low, high = low - 0.5, high + 0.5
    return low, high


def depth_rgb(depth_mm: np.ndarray, *, low_mm: float, high_mm: float) -> np.ndarray:
    """Turbo colours for depth (near = red, far = blue), grey where NaN; uint8 (H, W, 3) RGB."""
    import cv2

    d = np.asarray(depth_mm, dtype=np.float64)
    finite = np.isfinite(d)
    t = np.clip((np.where(finite, d, low_mm) - low_mm) / (high_mm - low_mm), 0.0, 1.0)
    index = np.round(255 * (1.0 - t)).astype(np.uint8)
    bgr = cv2.applyColorMap(index, cv2.COLORMAP_TURBO)
    rgb = bgr[..., ::-1].copy()
    rgb[~finite] = UNMEASURED_RGB
    return rgb


__all__ = ["deviation_rgb", "deviation_scale_um", "depth_range_mm", "depth_rgb", "nice_ceiling"]
