"""Reading and writing the files of a run folder: JSON without NaN, lossless images.

Every reader takes ``error``, the exception class its caller reports problems with
(``inspection`` passes its ``RunError``, ``reports`` its ``ReportError``); the message always
names the file.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

import exitcodes


class RunFolderError(ValueError):
    """A run-folder file is missing, unreadable or breaks the contract (the default error)."""

    exit_code = exitcodes.BAD_INPUT


ErrorType = type[Exception]


def finite_or_none(value: Any) -> float | None:
    """``value`` as a float, or None when it is None, NaN or infinite (JSON has no NaN)."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def jsonable(obj: Any) -> Any:
    """``obj`` with NumPy values, tuples and paths turned into JSON types (NaN and inf: None)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return finite_or_none(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def json_bytes(obj: Any) -> bytes:
    """The run folder's JSON encoding: :func:`jsonable`, two-space indent, a final newline."""
    return (json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n").encode("utf-8")


def read_json(path: str | os.PathLike[str], *, error: ErrorType = RunFolderError
              ) -> dict[str, Any]:
    """Read a JSON object; any problem raises ``error`` naming the file.

    Raises
    ------
    error
        The file is missing, not UTF-8 JSON, or holds something other than an object.
    """
    p = Path(path)
    if not p.is_file():
        raise error(f"{p}: file is missing")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{p}: not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise error(f"{p}: expected a JSON object, got {type(data).__name__}")
    return data


def encode_image(array: np.ndarray, ext: str, *, error: ErrorType = RunFolderError) -> bytes:
    """Encode an array losslessly: ``.png`` for 8/16-bit frames and masks, ``.tiff`` for float32."""
    import cv2

    ok, buffer = cv2.imencode(ext, array)
    if not ok:
        raise error(f"cannot encode a {array.dtype} {array.shape} array as {ext}")
    return bytes(buffer.tobytes())


def read_float_tiff(path: str | os.PathLike[str], *, error: ErrorType = RunFolderError
                    ) -> np.ndarray:
    """Read a depth map: a single-channel float32 TIFF, mm, NaN where unmeasured.

    The one reader is :func:`ocfn.io.read_float_tiff`; its :class:`ocfn.errors.FrameError`
    becomes ``error`` here.

    Returns
    -------
    ndarray, shape (H, W), float32
    """
    from ocfn.errors import FrameError
    from ocfn.io import read_float_tiff as read

    try:
        return read(path)
    except FrameError as exc:
        raise error(str(exc)) from exc


def read_frame(path: str | os.PathLike[str], *, grey: bool = False,
               error: ErrorType = RunFolderError) -> np.ndarray:
    """Read a raw frame (``frames/*.png``) as written, or as one grey channel.

    Parameters
    ----------
    path : path-like
    grey : bool
        False: the file's dtype and channels unchanged; True: colour converted to grey
        (:func:`ocfn.image.grey`, the bit depth kept).

    Returns
    -------
    ndarray, shape (H, W) (or (H, W, C) when colour is kept), uint8 or uint16
    """
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise error(f"{path}: not a readable image")
    if grey:
        from ocfn.image import grey as to_grey

        return to_grey(image, name=str(path))
    return image


def read_mask(path: str | os.PathLike[str], shape: tuple[int, int], *,
              error: ErrorType = RunFolderError) -> np.ndarray:
    """A region mask (``regions/*.png``, 0 / 255) as a bool array that must have ``shape``."""
    import cv2

    mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise error(f"{path}: region mask is missing or unreadable")
    if mask.shape != tuple(shape):
        raise error(f"{path}: mask is {mask.shape[::-1]} px, the depth map {tuple(shape)[::-1]}")
    return np.asarray(mask > 0)


__all__ = ["RunFolderError", "encode_image", "finite_or_none", "json_bytes", "jsonable",
           "read_float_tiff", "read_frame", "read_json", "read_mask"]
