"""The stereo calibration: the JSON contract (ARCHITECTURE §3), validated, frozen, saved atomically.

A calibration describes one raw sensor frame that holds both views side by side: where each view
lies in the frame (``roi``), each view's intrinsics (``K`` in px relative to the ROI's top-left
corner, ``dist`` in OpenCV's order ``k1 k2 p1 p2 k3``) and the pose of the right camera relative
to the left one (OpenCV's ``stereoCalibrate`` convention ``X_right = R @ X_left + T``, ``T`` in
mm).  Every problem is reported as a :class:`~ocfn.errors.CalibrationError` naming the source, the
key and the rule that was broken.

Examples
--------
>>> cal = Calibration.from_dict({
...     "format": "ocfn-calibration/1", "raw_size": [64, 20], "pixel_pitch_mm": 0.0024,
...     "left": {"roi": [0, 0, 32, 20], "K": [[40, 0, 16], [0, 40, 10], [0, 0, 1]],
...              "dist": [0, 0, 0, 0, 0]},
...     "right": {"roi": [32, 0, 32, 20], "K": [[40, 0, 16], [0, 40, 10], [0, 0, 1]],
...               "dist": [0, 0, 0, 0, 0]},
...     "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "T": [-4.0, 0, 0]})
>>> cal.baseline_mm
4.0
>>> Calibration.from_dict(cal.to_dict()) == cal
True
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ocfn.calibration_fields import as_array, as_int_tuple, fail
from ocfn.defaults import DEFAULT_MAX_RMS_PX
from ocfn.errors import CalibrationError, FrameError
from ocfn.io import write_text_atomic

FORMAT = "ocfn-calibration/1"
"""The value of the ``format`` key this module reads and writes."""

_TOP_KEYS = ("format", "raw_size", "pixel_pitch_mm", "left", "right", "R", "T")
_VIEW_KEYS = ("roi", "K", "dist")
_ROTATION_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class ViewCalibration:
    """One view of the binocular camera.

    Parameters
    ----------
    roi : tuple of int, (x, y, w, h)
        Where the view lies in the raw frame, px.
    K : ndarray, shape (3, 3), float64
        Camera matrix in px, relative to the ROI's top-left corner; upper-triangular with
        positive focal lengths and ``K[2, 2] == 1``.
    dist : ndarray, shape (5,), float64
        Distortion coefficients ``k1 k2 p1 p2 k3`` (OpenCV's order).
    extra : dict
        Any further keys of the view's JSON object, preserved as they are.
    """

    roi: tuple[int, int, int, int]
    K: np.ndarray
    dist: np.ndarray
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._validate(None, "view")

    def _validate(self, source: str | None, name: str) -> None:
        roi = as_int_tuple(self.roi, 4, f"{name}.roi", source)
        if roi[0] < 0 or roi[1] < 0 or roi[2] <= 0 or roi[3] <= 0:
            raise fail(source, f"{name}.roi",
                        f"x and y must be >= 0 and w and h > 0, got {list(roi)}")
        K = as_array(self.K, (3, 3), f"{name}.K", source)
        if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise fail(source, f"{name}.K",
                        "must be upper-triangular [[fx, s, cx], [0, fy, cy], [0, 0, 1]], "
                        f"got {K.tolist()}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise fail(source, f"{name}.K",
                        f"focal lengths fx, fy must be > 0 px, got {K[0, 0]}, {K[1, 1]}")
        dist = as_array(self.dist, (5,), f"{name}.dist", source)
        if not isinstance(self.extra, Mapping):
            raise fail(source, f"{name}.extra", "must be a mapping")
        object.__setattr__(self, "roi", roi)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "extra", copy.deepcopy(dict(self.extra)))

    @property
    def size(self) -> tuple[int, int]:
        """(w, h) of the view in px."""
        return self.roi[2], self.roi[3]

    @classmethod
    def from_dict(cls, d: Any, *, source: str | None = None, name: str = "view"
                  ) -> ViewCalibration:
        """Build a view from its JSON object; ``name`` prefixes the keys in messages."""
        if not isinstance(d, Mapping):
            raise fail(source, name, f"must be an object, got {type(d).__name__}")
        for key in _VIEW_KEYS:
            if key not in d:
                raise fail(source, f"{name}.{key}", "missing")
        extra = {k: v for k, v in d.items() if k not in _VIEW_KEYS}
        view = object.__new__(cls)
        for attr, value in (("roi", d["roi"]), ("K", d["K"]), ("dist", d["dist"]),
                            ("extra", extra)):
            object.__setattr__(view, attr, value)
        view._validate(source, name)
        return view

    def to_dict(self) -> dict:
        """The JSON object of this view (plain lists and numbers)."""
        out = {"roi": list(self.roi), "K": self.K.tolist(), "dist": self.dist.tolist()}
        out.update(copy.deepcopy(self.extra))
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ViewCalibration):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash((self.roi, self.K.tobytes(), self.dist.tobytes()))


@dataclass(frozen=True, eq=False)
class Calibration:
    """A binocular calibration: both views in one raw frame and their relative pose.

    Parameters
    ----------
    raw_size : tuple of int, (w, h)
        Size of the raw sensor frame, px.
    pixel_pitch_mm : float
        Sensor pixel pitch, mm (> 0).
    left, right : ViewCalibration
        The two views; each ROI must lie inside ``raw_size``.
    R : ndarray, shape (3, 3), float64
        Rotation from the left to the right camera (``X_right = R @ X_left + T``).
    T : ndarray, shape (3,), float64
        Translation from the left to the right camera, mm (non-zero).
    metadata : dict
        Optional free-form information (e.g. ``depth_range_mm``), preserved on save.
    extra : dict
        Any other top-level keys of the file, preserved on save.
    """

    raw_size: tuple[int, int]
    pixel_pitch_mm: float
    left: ViewCalibration
    right: ViewCalibration
    R: np.ndarray
    T: np.ndarray
    metadata: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._validate(None)

    def _validate(self, source: str | None) -> None:
        raw = as_int_tuple(self.raw_size, 2, "raw_size", source)
        if raw[0] <= 0 or raw[1] <= 0:
            raise fail(source, "raw_size", f"width and height must be > 0, got {list(raw)}")
        pitch = self.pixel_pitch_mm
        if isinstance(pitch, bool) or not isinstance(pitch, int | float | np.integer | np.floating):
            raise fail(source, "pixel_pitch_mm", f"must be a number, got {pitch!r}")
        pitch = float(pitch)
        if not math.isfinite(pitch) or pitch <= 0:
            raise fail(source, "pixel_pitch_mm", f"must be finite and > 0 mm, got {pitch}")
        for name in ("left", "right"):
            view = getattr(self, name)
            if not isinstance(view, ViewCalibration):
                raise fail(source, name, f"must be a ViewCalibration, got {type(view).__name__}")
            x, y, w, h = view.roi
            if x + w > raw[0] or y + h > raw[1]:
                raise fail(source, f"{name}.roi",
                            f"[{x}, {y}, {w}, {h}] reaches outside raw_size {list(raw)} "
                            f"(x + w = {x + w}, y + h = {y + h})")
        R = as_array(self.R, (3, 3), "R", source)
        if (np.abs(R.T @ R - np.eye(3)).max() > _ROTATION_TOL
                or abs(np.linalg.det(R) - 1) > _ROTATION_TOL):
            raise fail(source, "R", f"must be a rotation (orthonormal, det +1), got {R.tolist()}")
        T = as_array(self.T, (3,), "T", source)
        if not np.linalg.norm(T) > 0:
            raise fail(source, "T", "baseline must be non-zero")
        for name in ("metadata", "extra"):
            if not isinstance(getattr(self, name), Mapping):
                raise fail(source, name, "must be an object")
        object.__setattr__(self, "raw_size", raw)
        object.__setattr__(self, "pixel_pitch_mm", pitch)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "T", T)
        object.__setattr__(self, "metadata", copy.deepcopy(dict(self.metadata)))
        object.__setattr__(self, "extra", copy.deepcopy(dict(self.extra)))

    @property
    def baseline_mm(self) -> float:
        """Distance between the two camera centres, ``|T|`` in mm."""
        return float(np.linalg.norm(self.T))

    @classmethod
    def from_dict(cls, d: Any, *, source: str | None = None) -> Calibration:
        """Validate the JSON object ``d`` (ARCHITECTURE §3) and build a calibration.

        Parameters
        ----------
        d : mapping
            The parsed JSON object.
        source : str, optional
            Where ``d`` came from (a file path), used in error messages.

        Raises
        ------
        CalibrationError
            A key is missing, has the wrong shape or type, is non-finite or breaks a rule.
        """
        if not isinstance(d, Mapping):
            raise fail(source, "<top level>", f"must be a JSON object, got {type(d).__name__}")
        for key in _TOP_KEYS:
            if key not in d:
                raise fail(source, key, "missing")
        if d["format"] != FORMAT:
            raise fail(source, "format", f"must be {FORMAT!r}, got {d['format']!r}")
        metadata = d.get("metadata", {})
        if not isinstance(metadata, Mapping):
            raise fail(source, "metadata", f"must be an object, got {type(metadata).__name__}")
        extra = {k: v for k, v in d.items() if k not in _TOP_KEYS and k != "metadata"}
        cal = object.__new__(cls)
        values = {
            "raw_size": d["raw_size"], "pixel_pitch_mm": d["pixel_pitch_mm"],
            "left": ViewCalibration.from_dict(d["left"], source=source, name="left"),
            "right": ViewCalibration.from_dict(d["right"], source=source, name="right"),
            "R": d["R"], "T": d["T"], "metadata": metadata, "extra": extra,
        }
        for attr, value in values.items():
            object.__setattr__(cal, attr, value)
        cal._validate(source)
        return cal

    def to_dict(self) -> dict:
        """The JSON object of this calibration; ``metadata`` and extra keys are kept."""
        out: dict[str, Any] = {
            "format": FORMAT,
            "raw_size": list(self.raw_size),
            "pixel_pitch_mm": self.pixel_pitch_mm,
            "left": self.left.to_dict(),
            "right": self.right.to_dict(),
            "R": self.R.tolist(),
            "T": self.T.tolist(),
        }
        if self.metadata:
            out["metadata"] = copy.deepcopy(self.metadata)
        out.update(copy.deepcopy(self.extra))
        return out

    def geometry_key(self) -> str:
        """A hash of everything that determines rectification (not ``metadata``)."""
        h = hashlib.sha256()
        h.update(repr(self.raw_size).encode())
        for view in (self.left, self.right):
            h.update(repr(view.roi).encode())
            h.update(view.K.tobytes())
            h.update(view.dist.tobytes())
        h.update(self.R.tobytes())
        h.update(self.T.tobytes())
        return h.hexdigest()

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Calibration):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(self.geometry_key())


def load_calibration(path: str | os.PathLike) -> Calibration:
    """Read and validate a calibration JSON file.

    Raises
    ------
    CalibrationError
        The file cannot be read, is not JSON, or breaks the contract (the message names the key).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(f"{p}: cannot read the calibration file ({exc.strerror})") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationError(
            f"{p}: not valid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from exc
    return Calibration.from_dict(data, source=str(p))


def save_calibration(cal: Calibration, path: str | os.PathLike) -> Path:
    """Write ``cal`` as JSON atomically (a temporary file in the same folder, then a rename)."""
    if not isinstance(cal, Calibration):
        raise TypeError(f"save_calibration needs a Calibration, got {type(cal).__name__}")
    p = Path(path)
    return write_text_atomic(p, json.dumps(cal.to_dict(), indent=2) + "\n")


def rms_warning(cal: Calibration, *, max_rms_px: float = DEFAULT_MAX_RMS_PX,
                source: str | None = None) -> str | None:
    """A warning when ``cal``'s recorded fit RMS is above ``max_rms_px``, else ``None``.

    Reads ``metadata.fit.rms_px`` (written by ``ocfn calibrate``); a calibration without it
    (the virtual rig's exact one, a hand-written file) gets no warning.
    """
    fit = cal.metadata.get("fit") if isinstance(cal.metadata, Mapping) else None
    rms = fit.get("rms_px") if isinstance(fit, Mapping) else None
    if isinstance(rms, bool) or not isinstance(rms, int | float) or not rms > max_rms_px:
        return None
    where = f"{source}: " if source else ""
    forced = " (it was written with --force)" if fit and fit.get("forced") else ""
    return (f"{where}the calibration's fit RMS reprojection error is {rms:.3g} px "
            f"(metadata.fit.rms_px), above the {max_rms_px:g} px limit{forced}; depths from it "
            "may be wrong: recalibrate with ocfn calibrate and check its worst frames")


def split_views(frame: np.ndarray, cal: Calibration) -> tuple[np.ndarray, np.ndarray]:
    """Cut a raw frame into its left and right views.

    Parameters
    ----------
    frame : ndarray, shape (H, W) or (H, W, C)
        The whole raw sensor frame; ``(W, H)`` must equal ``cal.raw_size``.
    cal : Calibration

    Returns
    -------
    left, right : ndarray, shape (h, w) or (h, w, C)
        Views (not copies) of ``frame`` at the two ROIs.

    Raises
    ------
    FrameError
        The frame is not an image or its size differs from ``raw_size`` (both sizes are named).
    """
    frame = np.asarray(frame)
    if frame.ndim not in (2, 3):
        raise FrameError(f"raw frame must be 2-D (H, W) or 3-D (H, W, C), got shape {frame.shape}")
    h, w = frame.shape[:2]
    if (w, h) != cal.raw_size:
        raise FrameError(
            f"raw frame is {w}x{h} px (w x h) but the calibration's raw_size is "
            f"{cal.raw_size[0]}x{cal.raw_size[1]} px"
        )
    out = []
    for view in (cal.left, cal.right):
        x, y, vw, vh = view.roi
        out.append(frame[y:y + vh, x:x + vw])
    return out[0], out[1]


__all__ = [
    "DEFAULT_MAX_RMS_PX",
    "FORMAT",
    "Calibration",
    "ViewCalibration",
    "load_calibration",
    "rms_warning",
    "save_calibration",
    "split_views",
]
