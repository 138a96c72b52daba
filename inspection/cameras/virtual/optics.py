"""Optics of one metalens view: point-spread function, depth-dependent defocus, vignetting.

The metalens phase profile (paper eq. 1), ``φ(x, y) = −(2π/λ)(√(x² + y² + f²) − f)``, turns a
plane wave into a perfect spherical wave converging on the focus, so the light it *focuses* forms
the diffraction-limited Airy pattern of its 2.6 mm circular aperture. Only 74 % of the incident
power is focused (the measured efficiency, paper Fig. 2f); the rest leaves the metasurface
mostly unfocused (zero order and scattered light) and lands as a broad halo about the size of the
aperture's shadow on the sensor. The point-spread function is therefore modelled as

    PSF = η · (Airy ⊗ defocus disc) + (1 − η) · halo,          η = 0.74,

with the defocus disc of geometric diameter ``c = A · |v − v_z| / v_z`` (thin lens, ``v_z`` the
image distance of an object at depth z) and the halo a uniform disc of diameter ≈ A on the sensor.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from scipy.special import j1

#: fraction of the power focused into the diffraction-limited core (paper: 74 %)
FOCUSING_EFFICIENCY = 0.74


def airy_kernel(*, f_number: float, wavelength_um: float, pixel_um: float,
                radius_px: int = 4, oversample: int = 9) -> np.ndarray:
    """Airy pattern integrated over square pixels, normalised to sum 1.

    ``I(r) = [2 J1(x) / x]²`` with ``x = π r / (λ N)`` (Fraunhofer diffraction of a circular
    aperture). Returns a (2·radius+1)² float64 kernel.
    """
    n = 2 * radius_px + 1
    sub = (np.arange(n * oversample) + 0.5) / oversample - n / 2.0
    xx, yy = np.meshgrid(sub, sub)
    r_um = np.hypot(xx, yy) * pixel_um
    x = np.pi * r_um / (wavelength_um * f_number)
    with np.errstate(invalid="ignore", divide="ignore"):
        inten = np.where(x > 1e-9, (2.0 * j1(x) / x) ** 2, 1.0)
    kern = inten.reshape(n, oversample, n, oversample).sum(axis=(1, 3))
    return kern / kern.sum()


def disc_kernel(diameter_px: float, *, oversample: int = 8) -> np.ndarray:
    """Anti-aliased uniform disc (geometric defocus blur) of the given diameter, sum 1."""
    if diameter_px <= 1.0:
        return np.ones((1, 1))
    radius = diameter_px / 2.0
    half = int(np.ceil(radius))
    n = 2 * half + 1
    sub = (np.arange(n * oversample) + 0.5) / oversample - n / 2.0
    xx, yy = np.meshgrid(sub, sub)
    inside = (np.hypot(xx, yy) <= radius).astype(np.float64)
    kern = inside.reshape(n, oversample, n, oversample).mean(axis=(1, 3))
    return kern / kern.sum()


@lru_cache(maxsize=64)
def core_kernel(diameter_px: float, f_number: float, wavelength_um: float,
                pixel_um: float) -> np.ndarray:
    """The focused part of the PSF for a defocus-disc diameter: Airy ⊗ disc, float32, sum 1."""
    airy = airy_kernel(f_number=f_number, wavelength_um=wavelength_um, pixel_um=pixel_um)
    disc = disc_kernel(diameter_px)
    pad = disc.shape[0] // 2
    airy_p = np.pad(airy, pad)
    kern = cv2.filter2D(airy_p, -1, disc[::-1, ::-1], borderType=cv2.BORDER_CONSTANT)
    kern = np.clip(kern, 0.0, None)
    return (kern / kern.sum()).astype(np.float32)


def blur_diameter_px(depth_mm: np.ndarray, *, focal_length_mm: float, sensor_distance_mm: float,
                     aperture_mm: float, pixel_pitch_mm: float) -> np.ndarray:
    """Geometric defocus-blur diameter on the sensor (px) for objects at ``depth_mm``.

    Thin lens: the object at z images at ``v_z = 1 / (1/f − 1/z)``; with the sensor at ``v`` the
    blur circle has diameter ``A · |v − v_z| / v_z``. Non-finite depths give 0.
    """
    z = np.asarray(depth_mm, dtype=np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv_vz = np.float32(1.0 / focal_length_mm) - 1.0 / z
        c_mm = aperture_mm * np.abs(sensor_distance_mm * inv_vz - 1.0)
    c = c_mm / np.float32(pixel_pitch_mm)
    return np.where(np.isfinite(c), c, 0.0).astype(np.float32)


#: blur diameters (px) at which the core kernel is precomputed; others interpolate linearly
BLUR_LEVELS_PX = (0.0, 1.5, 3.0, 4.5, 6.0, 8.0, 10.0, 12.5, 15.0, 18.0, 22.0, 27.0)
#: rows per band when filtering only where a blur level is used
_BAND_ROWS = 150


def apply_defocus(image: np.ndarray, blur_px: np.ndarray, *, f_number: float,
                  wavelength_um: float, pixel_um: float) -> np.ndarray:
    """Blur ``image`` with the depth-dependent focused PSF (per-pixel blur diameter).

    Every pixel spreads its light with its own PSF (a *scatter* model, so no light is created
    or lost at depth edges): the pixel's blur diameter is split linearly between the two
    precomputed levels that bracket it, each level's share of the image forms a layer, and
    each layer is convolved with that level's kernel (only over the bands of rows and columns
    where it has light). Light spread past the view's border is lost, as it leaves the view.
    Returns float32, same shape.
    """
    img = np.asarray(image, dtype=np.float32)
    h, w = img.shape
    levels = np.asarray(BLUR_LEVELS_PX, dtype=np.float32)
    out = np.zeros_like(img)
    for b0 in range(0, h, _BAND_ROWS):
        b1 = min(b0 + _BAND_ROWS, h)
        band = img[b0:b1]
        lit = band != 0
        if not lit.any():
            continue
        c = np.clip(blur_px[b0:b1], 0.0, levels[-1])
        idx = np.clip(np.searchsorted(levels, c, side="right") - 1, 0, len(levels) - 2)
        frac = ((c - levels[idx]) / (levels[idx + 1] - levels[idx])).astype(np.float32)
        present = np.flatnonzero(np.bincount(idx[lit], minlength=len(levels)))
        for level in sorted(set(present) | set(present + 1)):
            lower = (idx == level) & lit                  # bracket starts at this level
            upper = (idx == level - 1) & (frac > 0) & lit  # bracket ends at this level
            use = lower | upper
            cols = np.flatnonzero(use.any(axis=0))
            if cols.size == 0:
                continue
            c0, c1 = int(cols[0]), int(cols[-1]) + 1
            weight = (np.where(lower[:, c0:c1], 1.0 - frac[:, c0:c1], 0.0)
                      + np.where(upper[:, c0:c1], frac[:, c0:c1], 0.0)).astype(np.float32)
            kern = core_kernel(float(levels[level]), f_number, wavelength_um, pixel_um)
            reach = kern.shape[0] // 2
            block = cv2.copyMakeBorder(band[:, c0:c1] * weight, reach, reach, reach, reach,
                                       cv2.BORDER_CONSTANT, value=0.0)
            spread = cv2.filter2D(block, -1, kern, borderType=cv2.BORDER_CONSTANT)
            # the spread block covers rows b0-reach..b1+reach, cols c0-reach..c1+reach
            r_lo, r_hi = max(b0 - reach, 0), min(b1 + reach, h)
            k_lo, k_hi = max(c0 - reach, 0), min(c1 + reach, w)
            out[r_lo:r_hi, k_lo:k_hi] += spread[r_lo - (b0 - reach):r_hi - (b0 - reach),
                                                k_lo - (c0 - reach):k_hi - (c0 - reach)]
    return out


def vignetting(x: np.ndarray, y: np.ndarray, *, edge_falloff: float = 0.1) -> np.ndarray:
    """Relative illumination of each pixel from its normalized ray ``(x, y, 1)``.

    The natural cos⁴θ law times an empirical quadratic fall-off of the metasurface's efficiency
    with field angle (``edge_falloff`` lost at the corner of the view). float32 in (0, 1].
    """
    r2 = x * x + y * y
    cos4 = 1.0 / (1.0 + r2) ** 2
    extra = 1.0 - edge_falloff * r2 / max(float(r2.max()), 1e-12)
    return (cos4 * extra).astype(np.float32)


def halo_kernel_diameter_px(*, aperture_mm: float, pixel_pitch_mm: float) -> float:
    """Diameter (px) of the unfocused light's patch: the aperture's shadow on the sensor."""
    return aperture_mm / pixel_pitch_mm


def apply_halo(canvas: np.ndarray, *, diameter_px: float, factor: int = 8) -> np.ndarray:
    """Spread ``canvas`` (the whole raw sensor) with the uniform halo disc, energy preserved.

    The halo is hundreds of px wide and smooth, so it is computed on a grid ``factor`` times
    coarser and interpolated back; light from one view spills into the gap between the views as
    it does on the real sensor. Returns float32, same shape.
    """
    h, w = canvas.shape
    small = cv2.resize(canvas, (max(1, w // factor), max(1, h // factor)),
                       interpolation=cv2.INTER_AREA)
    kern = disc_kernel(diameter_px / factor, oversample=2).astype(np.float32)
    spread = cv2.filter2D(small, -1, kern, borderType=cv2.BORDER_CONSTANT)
    # the disc leaks energy over the border of the coarse grid: that light misses the sensor
    return cv2.resize(spread, (w, h), interpolation=cv2.INTER_LINEAR)
