"""The checked readers of a calibration's fields: finite arrays of a shape, integer tuples.

Every problem is a :class:`~ocfn.errors.CalibrationError` naming the source, the key and the
rule that was broken (:func:`fail`); :mod:`ocfn.calibration` builds on them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ocfn.errors import CalibrationError

__all__ = ["as_array", "as_int_tuple", "fail"]


def fail(source: str | None, key: str, problem: str) -> CalibrationError:
    """The error for a broken calibration key: the source, the key and the rule."""
    where = f"{source}: " if source else ""
    return CalibrationError(f"{where}calibration key {key!r}: {problem}")


def as_array(value: Any, shape: tuple[int, ...], key: str, source: str | None) -> np.ndarray:
    """A finite float64 copy of ``value`` with exactly ``shape``, read-only."""
    if isinstance(value, np.ndarray):
        arr = value
    else:
        try:
            arr = np.asarray(value, dtype=object)
        except (TypeError, ValueError) as exc:
            raise fail(source, key, f"not a numeric array ({exc})") from None
    if arr.shape != shape:
        expected = (f"shape {list(shape)} (a list of {shape[0]} numbers)" if len(shape) == 1
                    else f"shape {list(shape)}")
        shown = value.tolist() if isinstance(value, np.ndarray) else value
        what = (f"{type(shown).__name__} {shown!r}" if arr.ndim == 0
                else f"shape {list(arr.shape)}: {shown!r}")
        raise fail(source, key, f"must have {expected}, got {what}"[:300])
    flat = arr.ravel().tolist()
    if any(isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating)
           for v in flat):
        raise fail(source, key, "every entry must be a number")
    out = np.array(flat, dtype=np.float64).reshape(shape)
    if not np.all(np.isfinite(out)):
        raise fail(source, key, f"every entry must be finite, got {out.tolist()}")
    out.setflags(write=False)
    return out


def as_int_tuple(value: Any, n: int, key: str, source: str | None) -> tuple[int, ...]:
    """``value`` as ``n`` integers (whole floats accepted, booleans refused)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, list | tuple) or len(value) != n:
        raise fail(source, key, f"must be a list of {n} integers, got {value!r}")
    out = []
    for v in value:
        if isinstance(v, bool):
            raise fail(source, key, f"must be a list of {n} integers, got {value!r}")
        if isinstance(v, float | np.floating) and math.isfinite(v) and float(v).is_integer():
            v = int(v)
        if not isinstance(v, int | np.integer):
            raise fail(source, key, f"must be a list of {n} integers, got {value!r}")
        out.append(int(v))
    return tuple(out)
