"""The veil of unfocused light: measured once, taken out of every raw frame before matching.

A metalens focuses only part of the light it collects (the paper measures 74 % at 532 nm); the
rest leaves the metasurface unfocused and lands on the sensor as a broad, smooth veil. Over the
raw sensor frame (both views and the gap between them)::

    I − b = η · F + (1 − η) · (K_D ⊛ L)

with ``b`` the black level (DN), ``L`` the light the lenses collect (zero outside the views'
ROIs), ``F`` its focused image (``L`` through the lens's point-spread function) and ``K_D`` a
uniform disc of diameter ``D`` px (the aperture's shadow on the sensor), normalised to 1. The
veil lifts every dark pixel by the brightness around it, up to half a view away, and is not the
same in the two views at the same scene point (each view's veil gathers light from its own
half of the sensor): a smooth difference between the views that the matcher, which also
compares raw intensities, cannot tell from a difference of the scene. On the virtual rig's
weakly textured white card it wins over the scene's true disparity and pulls matches to ~0 px.

:func:`remove_veil` solves for ``L`` on a coarser grid (:func:`grid_factor`: 16 px cells on
the rig, whose veil is about 1 080 px across; the veil is smooth over its disc, and ``F`` is
replaced by ``L`` there, the PSF being a few px wide) by the fixed-point iteration
``L ← (I − b − (1 − η) K_D ⊛ L) / η`` (a contraction, factor ``(1 − η) / η`` < 1 for
η > 0.5), and subtracts ``(1 − η) K_D ⊛ L``, bilinearly interpolated back, from the
full-resolution frame. Nothing is divided: the frame keeps its scale and its noise.

:func:`measure_veil` finds ``η``, ``D`` and ``b`` from one capture of a small bright target on a
black field (the virtual rig's ``veil-target`` scene): outside the target every pixel is veil
and black level, and the veil's reach and height there fix ``D`` and ``η``. The result goes into
the calibration's ``metadata["veil"]`` (:func:`veil_from_metadata` reads it back).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import cv2
import numpy as np
from scipy import optimize

from ocfn.errors import CalibrationError, FrameError

#: the veil is computed on a grid at most this many times coarser than the raw frame (px per
#: cell), and fine enough that the veil's disc spans at least :data:`DISC_CELLS` cells
GRID_FACTOR = 16
DISC_CELLS = 20

#: fixed-point iterations stop when the largest change of L falls below this share of its peak
_TOLERANCE = 1e-4
_MAX_ITERATIONS = 40


@dataclass(frozen=True)
class Veil:
    """The unfocused-light model of one camera.

    Attributes
    ----------
    efficiency : float
        η, the share of the collected light that is focused, in (0.5, 1].
    diameter_px : float
        D, the diameter of the veil's disc on the raw sensor, px.
    black_level_dn : float
        b, the sensor's offset in the frame's digital numbers.
    """

    efficiency: float
    diameter_px: float
    black_level_dn: float

    def __post_init__(self) -> None:
        if not (0.5 < self.efficiency <= 1.0):
            raise CalibrationError(f"veil efficiency must be in (0.5, 1], got {self.efficiency!r}")
        if not (math.isfinite(self.diameter_px) and self.diameter_px > 0):
            raise CalibrationError(f"veil diameter_px must be > 0, got {self.diameter_px!r}")
        if not math.isfinite(self.black_level_dn):
            raise CalibrationError(f"veil black_level_dn must be finite, got "
                                   f"{self.black_level_dn!r}")

    def to_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}


def veil_from_metadata(metadata: Mapping | None, *, source: str = "calibration") -> Veil | None:
    """The :class:`Veil` in a calibration's ``metadata["veil"]``, or None when it has none.

    Raises
    ------
    CalibrationError
        ``metadata.veil`` is present but not an object with ``efficiency``, ``diameter_px`` and
        ``black_level_dn`` numbers in range (the message names the source and the key).
    """
    if not isinstance(metadata, Mapping) or "veil" not in metadata:
        return None
    entry = metadata["veil"]
    if not isinstance(entry, Mapping):
        raise CalibrationError(f"{source}: metadata.veil must be an object, got "
                               f"{type(entry).__name__}")
    values = {}
    for key in ("efficiency", "diameter_px", "black_level_dn"):
        value = entry.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CalibrationError(f"{source}: metadata.veil.{key} must be a number, got "
                                   f"{value!r}")
        values[key] = float(value)
    try:
        return Veil(**values)
    except CalibrationError as exc:
        raise CalibrationError(f"{source}: metadata.{exc}") from None


def disc(diameter_px: float, *, oversample: int = 4) -> np.ndarray:
    """A uniform disc of the given diameter, anti-aliased, float32, summing to 1."""
    radius = max(diameter_px, 1.0) / 2.0
    half = int(math.ceil(radius))
    n = 2 * half + 1
    sub = (np.arange(n * oversample) + 0.5) / oversample - n / 2.0
    inside = (np.hypot(*np.meshgrid(sub, sub)) <= radius).astype(np.float64)
    kern = inside.reshape(n, oversample, n, oversample).mean(axis=(1, 3))
    return (kern / kern.sum()).astype(np.float32)


def _lit_mask(shape: tuple[int, int], rois) -> np.ndarray:
    mask = np.zeros(shape, np.float32)
    for x, y, w, h in rois:
        mask[y:y + h, x:x + w] = 1.0
    return mask


def _coarse(image: np.ndarray, factor: int) -> np.ndarray:
    h, w = image.shape
    return cv2.resize(image, (max(1, round(w / factor)), max(1, round(h / factor))),
                      interpolation=cv2.INTER_AREA)


def _collected_light(signal: np.ndarray, support: np.ndarray, efficiency: float,
                     kernel: np.ndarray) -> np.ndarray:
    """``L`` on the coarse grid from ``signal = I − b`` (module doc), zero off ``support``."""
    spill = np.float32(1.0 - efficiency)
    light = signal * support / np.float32(efficiency)
    peak = max(float(np.abs(light).max()), 1e-12)
    for _ in range(_MAX_ITERATIONS):
        veil = spill * cv2.filter2D(light, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        new = (signal - veil) * support / np.float32(efficiency)
        change = float(np.abs(new - light).max())
        light = new
        if change <= _TOLERANCE * peak:
            break
    return light


def grid_factor(diameter_px: float) -> int:
    """px per cell of the grid the veil is solved on: :data:`GRID_FACTOR`, or finer so that
    the disc spans :data:`DISC_CELLS` cells (1 at most for a disc under 40 px)."""
    return int(min(GRID_FACTOR, max(1, diameter_px // DISC_CELLS)))


def veil_map(frame: np.ndarray, rois, veil: Veil, *, factor: int | None = None) -> np.ndarray:
    """The veil ``(1 − η) K_D ⊛ L`` over the whole raw frame, DN, float32 (module doc).

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        The raw grey frame (both views), any real dtype.
    rois : sequence of (x, y, w, h)
        Where light lands: the views' ROIs. ``L`` is zero elsewhere.
    veil : Veil
    factor : int, optional
        px per cell of the grid it is solved on; default :func:`grid_factor`.
    """
    h, w = frame.shape
    factor = grid_factor(veil.diameter_px) if factor is None else factor
    signal = _coarse(frame.astype(np.float32) - np.float32(veil.black_level_dn), factor)
    # a cell partly in a view: its mean is η·(mean light) + veil all the same, so it is solved
    support = (_coarse(_lit_mask((h, w), rois), factor) > 0.0).astype(np.float32)
    scale_x, scale_y = w / signal.shape[1], h / signal.shape[0]
    kernel = disc(veil.diameter_px / (0.5 * (scale_x + scale_y)))
    light = _collected_light(signal, support, veil.efficiency, kernel)
    coarse = np.float32(1.0 - veil.efficiency) * cv2.filter2D(
        light, -1, kernel, borderType=cv2.BORDER_CONSTANT)
    return cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR)


def remove_veil(frame: np.ndarray, rois, veil: Veil) -> np.ndarray:
    """``frame`` less its veil (module doc), same dtype and scale.

    Integer frames are rounded and clipped to their dtype's range (the black level stays where
    it was: a dark pixel reads ``b`` plus its noise, as a pixel without veil would).

    Raises
    ------
    FrameError
        ``frame`` is not a 2-D grey image.
    """
    if frame.ndim != 2:
        raise FrameError(f"remove_veil needs a grey (H, W) frame, got shape {frame.shape}")
    out = frame.astype(np.float32) - veil_map(frame, rois, veil)
    if np.issubdtype(frame.dtype, np.integer):
        info = np.iinfo(frame.dtype)
        np.rint(out, out=out)
        np.clip(out, info.min, info.max, out=out)
    return out.astype(frame.dtype)


@dataclass(frozen=True)
class VeilFit:
    """What :func:`measure_veil` found, with the evidence."""

    veil: Veil
    rms_dn: float  # RMS of the model's residual on the dark field, coarse grid, DN
    target_dn: float  # the target's median level above the black level, DN
    dark_cells: int  # coarse cells of the dark field the fit used
    grid_factor: int

    def metadata(self, *, source: str) -> dict:
        """The calibration's ``metadata["veil"]`` entry."""
        return {**self.veil.to_dict(), "fit_rms_dn": round(self.rms_dn, 4),
                "target_dn": round(self.target_dn, 2), "dark_cells": self.dark_cells,
                "grid_factor": self.grid_factor, "measured_from": source}


def measure_veil(frame: np.ndarray, rois, *, factor: int = GRID_FACTOR) -> VeilFit:
    """Measure η, D and the black level from a capture of a bright target on a black field.

    The target is found as the cells above half the frame's bright level; the dark field is
    every cell of the views at least two coarse cells away from it. For given (η, D) the
    collected light ``L`` follows from the target's cells (the iteration of
    :func:`remove_veil`, ``L`` zero on the dark field) and the dark field must read ``b`` plus
    the veil; ``b`` enters linearly and is solved in closed form, (η, D) by a bounded search
    (D on a log scale, 32 px to the frame's width).

    Raises
    ------
    FrameError
        No bright target, a target that covers most of the view, or too little dark field.
    """
    if frame.ndim != 2:
        raise FrameError(f"measure_veil needs a grey (H, W) frame, got shape {frame.shape}")
    h, w = frame.shape
    raw = _coarse(frame.astype(np.float32), factor)
    lit = _coarse(_lit_mask((h, w), rois), factor) > 0.99
    floor = float(np.percentile(raw[lit], 5))
    top = float(np.percentile(raw[lit], 99.9))
    target = lit & (raw > floor + 0.5 * (top - floor))
    if not target.any() or top - floor < 20.0:
        raise FrameError(f"veil target: no bright target in the views (5th / 99.9th percentile "
                         f"{floor:.0f} / {top:.0f} DN)")
    near = cv2.dilate(target.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    dark = lit & ~near
    if dark.sum() < 0.3 * lit.sum():
        raise FrameError(f"veil target: the bright target covers too much of the views "
                         f"({100 * (1 - dark.sum() / lit.sum()):.0f} % with its margin); the dark "
                         f"field around it must be at least 30 %")
    support = cv2.dilate(target.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(np.float32)
    scale = 0.5 * (w / raw.shape[1] + h / raw.shape[0])
    ones = np.ones_like(raw)

    def solve(params) -> tuple[float, float]:
        efficiency, diameter = float(params[0]), math.exp(float(params[1]))
        kernel = disc(diameter / scale)
        spill = np.float32(1.0 - efficiency)

        def predicted(signal):
            light = _collected_light(signal, support, efficiency, kernel)
            return spill * cv2.filter2D(light, -1, kernel, borderType=cv2.BORDER_CONSTANT)

        # dark = b + veil(I − b) = b + veil(I) − b·veil(1): linear in b
        v_i, v_1 = predicted(raw)[dark], predicted(ones)[dark]
        a = 1.0 - v_1
        black = float(np.dot(a, raw[dark] - v_i) / max(float(np.dot(a, a)), 1e-12))
        resid = raw[dark] - v_i - black * a
        return float(np.sqrt(np.mean(resid * resid))), black

    # a coarse grid first (the residual has one basin per D, not one overall), then Nelder-Mead
    best = None
    for efficiency in (0.6, 0.75, 0.9):
        for log_d in np.linspace(math.log(32.0), math.log(float(w)), 12):
            rms = solve((efficiency, log_d))[0]
            if best is None or rms < best[0]:
                best = (rms, efficiency, log_d)
    assert best is not None
    res = optimize.minimize(lambda p: solve((min(max(p[0], 0.501), 1.0), p[1]))[0],
                            x0=[best[1], best[2]], method="Nelder-Mead",
                            options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 400})
    efficiency = min(max(float(res.x[0]), 0.501), 1.0)
    rms, black = solve((efficiency, float(res.x[1])))
    veil = Veil(efficiency=efficiency, diameter_px=math.exp(float(res.x[1])),
                black_level_dn=black)
    return VeilFit(veil=veil, rms_dn=rms, target_dn=float(np.median(raw[target])) - black,
                   dark_cells=int(dark.sum()), grid_factor=factor)
