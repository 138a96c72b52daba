"""Calibrations of an already rectified pair: a Middlebury ``calib.txt`` or a minimal JSON.

A rectified pair needs no raw-frame fields (ROIs, distortion, rotation, pixel pitch): only the
focal length ``fx`` (px), each view's ``cx`` (px), the common ``cy`` (px) and the baseline (mm).
Both forms are turned into a :class:`~ocfn.calibration.Calibration` of two side-by-side views
with ``R = I``, ``T = (-B, 0, 0)`` and no distortion, which :func:`ocfn.rectify.rectified_geometry`
reads back as ``fx``, ``B`` and ``doffs = cx_right - cx_left``.

Middlebury ``calib.txt`` (MiddEval3)::

    cam0=[1038.018 0 322.037; 0 1038.018 243.393; 0 0 1]
    cam1=[1038.018 0 375.308; 0 1038.018 243.393; 0 0 1]
    doffs=53.271
    baseline=176.252      # mm
    width=718
    height=496
    ndisp=73              # disparities lie in [0, ndisp): metadata disparity_limits_px

Minimal JSON (``"format": "ocfn-rectified/1"``)::

    {"format": "ocfn-rectified/1", "fx_px": 1038.0, "cx_left_px": 322.0,
     "cx_right_px": 375.3, "cy_px": 243.4, "baseline_mm": 176.3}

with optional ``fy_px``, ``size_px`` ``[w, h]`` (else the views' size) and ``metadata``.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ocfn.calibration import FORMAT, Calibration, load_calibration
from ocfn.errors import CalibrationError

__all__ = [
    "RECTIFIED_FORMAT",
    "load_any_calibration",
    "parse_middlebury_calib",
    "rectified_calibration",
]

RECTIFIED_FORMAT = "ocfn-rectified/1"


def rectified_calibration(*, fx_px: float, cx_left_px: float, cx_right_px: float, cy_px: float,
                          baseline_mm: float, size_px: tuple[int, int],
                          fy_px: float | None = None, metadata: dict | None = None,
                          source: str | None = None) -> Calibration:
    """The :class:`Calibration` of a rectified pair from its few numbers.

    Parameters
    ----------
    fx_px, cx_left_px, cx_right_px, cy_px : float
        Focal length and principal points of the rectified views, px.
    baseline_mm : float
        Distance between the camera centres, mm (> 0).
    size_px : (int, int)
        (w, h) of each view.
    fy_px : float, optional
        Default ``fx_px``.
    metadata : dict, optional
        Stored as the calibration's metadata (``depth_range_mm``, ``disparity_limits_px``...).
    """
    where = f"{source}: " if source else ""
    values = {"fx_px": fx_px, "cx_left_px": cx_left_px, "cx_right_px": cx_right_px,
              "cy_px": cy_px, "baseline_mm": baseline_mm}
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            raise CalibrationError(f"{where}calibration key {key!r}: must be a finite number, "
                                   f"got {value!r}")
    if fx_px <= 0 or baseline_mm <= 0:
        raise CalibrationError(f"{where}calibration keys 'fx_px'/'baseline_mm': must be > 0, "
                               f"got {fx_px}, {baseline_mm}")
    w, h = (int(v) for v in size_px)
    fy = float(fy_px if fy_px is not None else fx_px)

    def view(x0: int, cx: float) -> dict[str, Any]:
        return {"roi": [x0, 0, w, h], "K": [[float(fx_px), 0.0, float(cx)], [0.0, fy, float(cy_px)],
                                             [0.0, 0.0, 1.0]], "dist": [0.0] * 5}

    meta = {"rectified": True, **(metadata or {})}
    return Calibration.from_dict({
        "format": FORMAT, "raw_size": [2 * w, h], "pixel_pitch_mm": 1.0,
        "left": view(0, cx_left_px), "right": view(w, cx_right_px),
        "R": np.eye(3).tolist(), "T": [-float(baseline_mm), 0.0, 0.0], "metadata": meta,
    }, source=source)


_MATRIX = re.compile(r"\[([^\]]*)\]")


def parse_middlebury_calib(text: str, *, source: str = "calib.txt") -> Calibration:
    """A :class:`Calibration` from the text of a Middlebury (MiddEval3) ``calib.txt``.

    ``ndisp`` becomes ``metadata["disparity_limits_px"] = [0, ndisp]`` (the interval the
    automatic depth range searches); ``vmin``/``vmax`` are kept under ``metadata["middlebury"]``
    and not used as a depth range.
    """
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if "=" in line:
            key, value = line.split("=", 1)
            fields[key.strip()] = value.strip()
    for key in ("cam0", "cam1", "baseline", "width", "height"):
        if key not in fields:
            raise CalibrationError(f"{source}: Middlebury calibration key {key!r} missing")

    def matrix(key: str) -> np.ndarray:
        match = _MATRIX.search(fields[key])
        try:
            numbers = [float(v) for v in match.group(1).replace(";", " ").split()] if match \
                else []
        except ValueError:
            numbers = []
        if len(numbers) != 9:
            raise CalibrationError(f"{source}: Middlebury calibration key {key!r} must be a 3x3 "
                                   f"matrix [a b c; d e f; g h i], got {fields[key]!r}")
        return np.array(numbers).reshape(3, 3)

    def number(key: str, kind=float):
        try:
            return kind(float(fields[key])) if kind is int else float(fields[key])
        except ValueError:
            raise CalibrationError(f"{source}: Middlebury calibration key {key!r} must be a "
                                   f"number, got {fields[key]!r}") from None

    K0, K1 = matrix("cam0"), matrix("cam1")
    meta: dict[str, Any] = {"source_format": "middlebury calib.txt",
                            "middlebury": {k: fields[k] for k in ("vmin", "vmax", "isint")
                                           if k in fields}}
    if "ndisp" in fields:
        meta["disparity_limits_px"] = [0.0, number("ndisp")]
    cal = rectified_calibration(
        fx_px=float(K0[0, 0]), fy_px=float(K0[1, 1]), cx_left_px=float(K0[0, 2]),
        cx_right_px=float(K1[0, 2]), cy_px=float(K0[1, 2]), baseline_mm=number("baseline"),
        size_px=(number("width", int), number("height", int)), metadata=meta, source=source)
    if "doffs" in fields and abs(number("doffs") - (K1[0, 2] - K0[0, 2])) > 0.01:
        raise CalibrationError(f"{source}: Middlebury calibration key 'doffs' = "
                               f"{fields['doffs']} differs from cam1 cx - cam0 cx = "
                               f"{K1[0, 2] - K0[0, 2]:.3f}")
    return cal


def _from_minimal(data: dict, source: str, size_px: tuple[int, int] | None) -> Calibration:
    keys = ("fx_px", "cx_left_px", "cx_right_px", "cy_px", "baseline_mm")
    for key in keys:
        if key not in data:
            raise CalibrationError(f"{source}: calibration key {key!r} missing (a rectified "
                                   f"calibration needs {', '.join(keys)})")
    size = data.get("size_px", size_px)
    if size is None:
        raise CalibrationError(f"{source}: calibration key 'size_px' missing and no views to "
                               "take the size from")
    metadata = data.get("metadata", {})
    if not isinstance(metadata, dict):
        raise CalibrationError(f"{source}: calibration key 'metadata' must be an object")
    return rectified_calibration(**{k: data[k] for k in keys}, fy_px=data.get("fy_px"),
                                 size_px=tuple(size), metadata=metadata, source=source)


def load_any_calibration(path: str | os.PathLike, *,
                         size_px: tuple[int, int] | None = None) -> Calibration:
    """Read an ``ocfn`` calibration, a minimal rectified one, or a Middlebury ``calib.txt``.

    Parameters
    ----------
    path : path-like
        ``.json`` (``"format"`` decides: ``ocfn-calibration/1`` or ``ocfn-rectified/1``) or
        Middlebury text (``cam0=[...]`` lines).
    size_px : (int, int), optional
        The views' (w, h), for a minimal calibration without ``size_px``.

    Raises
    ------
    CalibrationError
        Unreadable, or a missing or malformed key (the message names the file and key).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(f"{p}: cannot read the calibration file ({exc.strerror})") from exc
    except UnicodeDecodeError:
        raise CalibrationError(f"{p}: cannot read the calibration file (not UTF-8 text: "
                               f"expected an ocfn calibration JSON or a Middlebury calib.txt)"
                               ) from None
    if text.lstrip().startswith("{"):
        try:
            data = json.loads(text)
        except json.JSONDecodeError:
            return load_calibration(p)  # its own message, with the line and column
        if isinstance(data, dict) and data.get("format") == RECTIFIED_FORMAT:
            return _from_minimal(data, str(p), size_px)
        return load_calibration(p)
    if re.search(r"^\s*cam0\s*=", text, re.MULTILINE):
        return parse_middlebury_calib(text, source=str(p))
    raise CalibrationError(f"{p}: not a calibration: expected JSON (format {FORMAT!r} or "
                           f"{RECTIFIED_FORMAT!r}) or a Middlebury calib.txt (cam0=[...])")
