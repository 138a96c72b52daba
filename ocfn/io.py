"""Reading frames and writing depth maps: 8/16-bit, colour and JPEG frames, float32 TIFF, PFM.

PFM is read and written by this module's own code, never by ``cv2.imread``: OpenCV 5 multiplies
the values by the header's ``|scale|`` (11.52 px of a Middlebury PFM with scale -1/255 comes back
as 2937). Every writer is atomic: a temporary file in the target folder, then a rename.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ocfn.errors import FrameError
from ocfn.image import grey, png_significant_bits


def to_grey(image: np.ndarray, *, name: str = "image") -> np.ndarray:
    """Convert an 8/16-bit grey, BGR or BGRA image to one channel, keeping the dtype.

    The integer-only form of :func:`ocfn.image.grey` (frames as files hold them).

    Raises
    ------
    FrameError
        Another dtype or shape.
    """
    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16):
        raise FrameError(f"{name}: must be 8- or 16-bit (uint8/uint16), got dtype {image.dtype}")
    return grey(image, name=name)


#: the frame files ``ocfn depth`` and a folder camera read (suffixes, lower case)
FRAME_SUFFIXES: tuple[str, ...] = (".png", ".tif", ".tiff", ".jpg", ".jpeg")
#: of those, the lossy ones
LOSSY_SUFFIXES: tuple[str, ...] = (".jpg", ".jpeg")

JPEG_WARNING = ("is a JPEG: lossy compression (8x8 blocks, ringing at edges) biases sub-pixel "
                "matching; use PNG or TIFF frames for measurement")


@dataclass(frozen=True)
class FrameFile:
    """A frame read from a file: the grey image and what the file declares about it.

    ``bit_depth`` is the PNG ``sBIT`` chunk's significant bits (None when the file declares
    none); ``lossy`` is True for JPEG, and ``warnings`` then says what that costs.
    """

    image: np.ndarray
    path: Path
    bit_depth: int | None = None
    lossy: bool = False
    warnings: tuple[str, ...] = ()


def is_frame_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` has one of :data:`FRAME_SUFFIXES` (any case)."""
    return Path(path).suffix.lower() in FRAME_SUFFIXES


def read_image(path: str | os.PathLike) -> FrameFile:
    """Read an 8/16-bit PNG or TIFF, or an 8-bit JPEG (grey or colour), as one grey channel.

    The same rules hold for a file named on the command line and for a folder camera's frames:
    the suffix must be one of :data:`FRAME_SUFFIXES`, colour is converted to grey
    (:func:`ocfn.image.grey`, the bit depth kept), a PNG's ``sBIT`` chunk gives the declared bit
    depth, and a JPEG comes with a warning.

    Raises
    ------
    FrameError
        The file is missing, has another suffix, cannot be decoded, or is not 8/16-bit.
    """
    p = Path(path)
    if not p.is_file():
        raise FrameError(f"{p}: no such image file")
    if not is_frame_file(p):
        raise FrameError(f"{p}: not a frame file: expected one of "
                         f"{', '.join(FRAME_SUFFIXES)}, got {p.suffix or 'no suffix'!r}")
    image = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FrameError(f"{p}: cannot decode the image (not a PNG/TIFF/JPEG OpenCV can read?)")
    lossy = p.suffix.lower() in LOSSY_SUFFIXES
    return FrameFile(image=to_grey(image, name=str(p)), path=p,
                     bit_depth=png_significant_bits(p), lossy=lossy,
                     warnings=(f"{p.name} {JPEG_WARNING}",) if lossy else ())


def read_frame(path: str | os.PathLike) -> np.ndarray:
    """Read a frame file as one grey channel (:func:`read_image` without the declarations).

    Returns
    -------
    ndarray, shape (H, W), uint8 or uint16
        Colour is converted to grey (ITU-R BT.601 weights); the bit depth is kept.

    Raises
    ------
    FrameError
        The file is missing, cannot be decoded, or is not 8/16-bit.
    """
    return read_image(path).image


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB blocks (run-folder and input hashes)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: the process's umask, read once at import (os.umask can only be read by setting it)
_UMASK = _current_umask()


def write_atomic(path: str | os.PathLike, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``.

    The temporary name is hidden and ends in ``.tmp`` + the target's suffix (writers such as
    ``cv2.imwrite`` choose the format from it), so leftovers of a killed process are easy to find.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.stem}.", suffix=f".tmp{p.suffix}", dir=p.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        # mkstemp makes the file private (0600); give it the permissions a plain open() would
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file, ``fsync`` and a rename.

    A process killed at any instant leaves the file either complete (old or new) or absent,
    never half-written. Missing parent folders are created.
    """
    payload = memoryview(data)
    return write_atomic(path, lambda tmp: tmp.write_bytes(payload))


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically (see :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_float_tiff(path: str | os.PathLike, data: np.ndarray) -> Path:
    """Write a 2-D map as a single-channel float32 TIFF (NaN kept), atomically.

    Parameters
    ----------
    path : path-like
        Target file; its suffix should be ``.tif`` or ``.tiff``.
    data : ndarray, shape (H, W)
        Converted to float32.
    """
    data = np.ascontiguousarray(data, dtype=np.float32)
    if data.ndim != 2:
        raise ValueError(f"write_float_tiff needs a 2-D array, got shape {data.shape}")
    if Path(path).suffix.lower() not in (".tif", ".tiff"):
        raise ValueError(f"{path}: a float32 TIFF needs a .tif/.tiff suffix")

    def write(tmp: Path) -> None:
        if not cv2.imwrite(str(tmp), data):
            raise OSError(f"{path}: OpenCV could not write the TIFF")

    return write_atomic(path, write)


def read_float_tiff(path: str | os.PathLike) -> np.ndarray:
    """Read a single-channel float32 TIFF written by :func:`write_float_tiff`.

    Returns
    -------
    ndarray, shape (H, W), float32
    """
    p = Path(path)
    if not p.is_file():
        raise FrameError(f"{p}: no such TIFF file")
    data = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if data is None:
        raise FrameError(f"{p}: cannot decode the TIFF")
    if data.dtype != np.float32 or data.ndim != 2:
        raise FrameError(f"{p}: expected a single-channel float32 map, got shape {data.shape} "
                         f"dtype {data.dtype}")
    return data


def read_pfm(path: str | os.PathLike) -> np.ndarray:
    """Read a PFM file (Middlebury's disparity format) with the values as stored.

    Handles ``Pf`` (grey) and ``PF`` (colour), both byte orders (the sign of the scale: negative
    = little-endian) and the bottom-to-top row order. The scale's magnitude is *not* applied
    (Middlebury stores disparities in px with scale -1/255), and ``inf`` (unknown) is kept.

    Returns
    -------
    ndarray, shape (H, W) or (H, W, 3), float32, top row first

    Raises
    ------
    FrameError
        Not a PFM, a malformed header, or a truncated file.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise FrameError(f"{p}: cannot read the PFM file ({exc.strerror})") from exc
    fields: list[bytes] = []
    pos = 0
    # Three header fields ("Pf", "W H", "scale"), each on its own line; the binary data
    # starts right after the single whitespace byte that ends the scale line.
    while len(fields) < 4:
        while pos < len(raw) and raw[pos:pos + 1].isspace():
            pos += 1
        start = pos
        while pos < len(raw) and not raw[pos:pos + 1].isspace():
            pos += 1
        if start == pos:
            raise FrameError(f"{p}: truncated PFM header")
        fields.append(raw[start:pos])
    pos += 1
    kind, w_s, h_s, scale_s = fields
    if kind not in (b"Pf", b"PF"):
        raise FrameError(f"{p}: not a PFM file (magic {kind[:8]!r}, expected b'Pf' or b'PF')")
    try:
        w, h, scale = int(w_s), int(h_s), float(scale_s)
    except ValueError:
        raise FrameError(f"{p}: malformed PFM header {b' '.join(fields[1:])!r}") from None
    if w <= 0 or h <= 0 or scale == 0 or not np.isfinite(scale):
        raise FrameError(f"{p}: malformed PFM header (w={w}, h={h}, scale={scale})")
    channels = 3 if kind == b"PF" else 1
    n = w * h * channels
    if len(raw) - pos < 4 * n:
        raise FrameError(f"{p}: PFM data truncated: {len(raw) - pos} bytes for {w}x{h}x{channels}")
    dtype = "<f4" if scale < 0 else ">f4"
    data = np.frombuffer(raw, dtype=dtype, count=n, offset=pos)
    shape = (h, w, channels) if channels == 3 else (h, w)
    return np.ascontiguousarray(data.reshape(shape)[::-1], dtype=np.float32)


def write_pfm(path: str | os.PathLike, data: np.ndarray, *, nan_to_inf: bool = True) -> Path:
    """Write a 2-D float map as a little-endian ``Pf`` PFM (scale -1), atomically.

    Parameters
    ----------
    path : path-like
    data : ndarray, shape (H, W)
        Converted to float32; rows are written bottom-to-top as the format requires.
    nan_to_inf : bool
        Write NaN as ``inf``, Middlebury's "unknown" (default True).
    """
    data = np.asarray(data, dtype=np.float32)
    if data.ndim != 2:
        raise ValueError(f"write_pfm needs a 2-D array, got shape {data.shape}")
    if nan_to_inf:
        data = np.where(np.isnan(data), np.float32(np.inf), data)
    h, w = data.shape
    payload = b"Pf\n%d %d\n-1.0\n" % (w, h) + data[::-1].astype("<f4").tobytes()
    return write_atomic(path, lambda tmp: tmp.write_bytes(payload))


__all__ = [
    "FRAME_SUFFIXES",
    "FrameFile",
    "is_frame_file",
    "read_image",
    "write_atomic",
    "write_bytes_atomic",
    "write_text_atomic",
    "read_float_tiff",
    "read_frame",
    "read_pfm",
    "sha256_file",
    "to_grey",
    "write_float_tiff",
    "write_pfm",
]
