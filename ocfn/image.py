"""One image normalisation: grey conversion, and the scale to [0, 1] from the declared bit depth.

Every stage of the pipeline that needs a grey image or grey levels in [0, 1] gets them here, so
they mean the same thing everywhere:

* :func:`grey` — one channel, the dtype kept (uint8, uint16, or finite float32); colour is in
  OpenCV's BGR(A) order and converted with its luma weights (ITU-R BT.601).
* :func:`normalise` — grey float32 in [0, 1] from the **declared** bit depth: ``value / (2**bits
  - 1)``, clipped to 1 (a value above the declared full scale is saturated, not a reason to
  rescale the image). The scale never depends on the image's content: one hot pixel changes one
  pixel, never every value.
* :func:`resolve_bit_depth` — which bit depth applies: the one declared (``--bit-depth``, the
  capture metadata, the calibration's ``metadata["bit_depth"]``, a PNG's ``sBIT`` chunk), else
  the container's (8 for uint8, 16 for uint16).
* :func:`matching_pair` — the 8-bit images SGBM matches: a contrast stretch between the views'
  joint 0.1 and 99.9 percentiles (SGBM's 8-bit cost needs the contrast; a hot pixel barely
  moves a percentile). This is the one place where the content sets a scale, and it never
  reaches the grey levels the prior, the refinement or the verification see.

The virtual rig's sensor is 12-bit and writes its values unshifted into 16-bit PNGs (0..4095);
it declares ``bit_depth = 12`` in its capture metadata, in its calibration's metadata and in the
``sBIT`` chunk of the PNGs a run stores.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

from ocfn.errors import FrameError

__all__ = [
    "BIT_DEPTHS",
    "add_png_sbit",
    "declared_bit_depth",
    "grey",
    "matching_pair",
    "normalise",
    "png_significant_bits",
    "resolve_bit_depth",
]

#: bit depths a frame may declare
BIT_DEPTHS: tuple[int, ...] = (8, 10, 12, 14, 16)

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def grey(image: np.ndarray, *, name: str = "image") -> np.ndarray:
    """One grey channel of an image, the dtype kept (float64 becomes float32).

    Parameters
    ----------
    image : ndarray, shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4)
        uint8, uint16 or float; colour in OpenCV's BGR(A) order.
    name : str
        What the image is, for error messages.

    Returns
    -------
    ndarray, shape (H, W), uint8, uint16 or float32

    Raises
    ------
    FrameError
        Another dtype or shape, or float values that are NaN or inf.
    """
    image = np.asarray(image)
    if image.dtype == np.float64:
        image = image.astype(np.float32)
    if image.dtype not in (np.uint8, np.uint16, np.float32):
        raise FrameError(f"{name}: must be 8/16-bit (uint8/uint16) or float, got dtype "
                         f"{image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3 and image.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        image = cv2.cvtColor(np.ascontiguousarray(image), code)
    if image.ndim != 2:
        raise FrameError(f"{name}: must be 2-D (H, W) grey or (H, W, 3|4) colour, got shape "
                         f"{image.shape}")
    if image.dtype == np.float32 and not np.isfinite(image).all():
        raise FrameError(f"{name}: holds NaN or inf values")
    return image


def resolve_bit_depth(image: np.ndarray, *declared: object, name: str = "image") -> int:
    """The bit depth that applies to ``image``: the first declared value, else the container's.

    Parameters
    ----------
    image : ndarray
        uint8 (8 bits at most) or uint16 (16 at most); float images are taken as already in
        [0, 1] and get 0.
    *declared : int or None
        Candidates in order of precedence (e.g. the command line, the capture metadata, the
        calibration's metadata); None is skipped.

    Raises
    ------
    FrameError
        A declared value that is not one of :data:`BIT_DEPTHS` or exceeds the container.
    """
    dtype = np.asarray(image).dtype
    if dtype.kind == "f":
        return 0
    container = 8 if dtype == np.uint8 else 16
    for value in declared:
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int | np.integer) \
                or int(value) not in BIT_DEPTHS:
            raise FrameError(f"{name}: declared bit depth {value!r} must be one of "
                             f"{', '.join(map(str, BIT_DEPTHS))}")
        if int(value) > container:
            raise FrameError(f"{name}: declared bit depth {int(value)} does not fit its "
                             f"{container}-bit container ({dtype})")
        return int(value)
    return container


def normalise(image: np.ndarray, bit_depth: int | None = None, *,
              name: str = "image") -> np.ndarray:
    """Grey float32 in [0, 1]: ``value / (2**bit_depth - 1)``, clipped to 1.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3|4)
        uint8, uint16, or float (taken as already normalised: values are clipped to [0, 1]).
    bit_depth : int, optional
        The declared bit depth (:func:`resolve_bit_depth`); default the container's. Never
        inferred from the values.

    Returns
    -------
    ndarray, shape (H, W), float32, in [0, 1]

    Examples
    --------
    >>> import numpy as np
    >>> frame = np.array([[0, 4095, 65535]], np.uint16)
    >>> normalise(frame, 12).tolist()
    [[0.0, 1.0, 1.0]]
    """
    g = grey(image, name=name)
    if g.dtype == np.float32:
        return np.clip(g, 0.0, 1.0)
    bits = resolve_bit_depth(g, bit_depth, name=name)
    out = g.astype(np.float32) * np.float32(1.0 / ((1 << bits) - 1))
    np.minimum(out, np.float32(1.0), out=out)
    return out


def matching_pair(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The uint8 grey images SGBM matches, with one intensity map for both views.

    uint8 grey input is returned as it is. Anything else is converted to grey and mapped
    linearly so that the 0.1 and 99.9 percentiles of both views together (sampled on an even
    grid of about 250 000 pixels) span 0..255. This is a contrast stretch for the matcher's
    8-bit cost, not a normalisation of grey levels: it keeps SGBM's discrimination the same at
    any exposure or gain (12-bit data in 16 bits, a dim scene), and a few extreme pixels (a hot
    pixel) barely move the percentiles. Grey levels in [0, 1] always come from
    :func:`normalise`.

    Raises
    ------
    FrameError
        The views differ in size, have an unsupported dtype or shape, or hold NaN/inf.
    """
    gl = grey(left, name="left view")
    gr = grey(right, name="right view")
    if gl.shape != gr.shape:
        raise FrameError(f"left view is {gl.shape[1]}x{gl.shape[0]} px but right view is "
                         f"{gr.shape[1]}x{gr.shape[0]} px")
    if gl.dtype == np.uint8 and gr.dtype == np.uint8:
        return np.ascontiguousarray(gl), np.ascontiguousarray(gr)
    step = max(1, int(math.sqrt(gl.size / 250_000)))
    sample = np.concatenate([gl[::step, ::step].ravel(), gr[::step, ::step].ravel()])
    lo, hi = np.percentile(sample.astype(np.float32), [0.1, 99.9])
    scale = 255.0 / (hi - lo) if hi > lo else 0.0

    def stretched(g: np.ndarray) -> np.ndarray:
        return cv2.convertScaleAbs(g.astype(np.float32, copy=False) - np.float32(lo), alpha=scale)

    return stretched(gl), stretched(gr)


# -- the PNG sBIT chunk: how a file declares its significant bits ------------------------------

def _chunks(data: bytes):
    pos = len(_PNG_MAGIC)
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        yield kind, pos, data[pos + 8:pos + 8 + length]
        pos += 12 + length


def png_significant_bits(path: str | Path) -> int | None:
    """The bit depth a PNG declares in its ``sBIT`` chunk (the grey or the largest channel's).

    Returns None for a file that is not a PNG or has no ``sBIT`` chunk before its image data.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
    except OSError:
        return None
    if not head.startswith(_PNG_MAGIC):
        return None
    for kind, _, body in _chunks(head):
        if kind == b"sBIT" and body:
            return max(body[:3])
        if kind == b"IDAT":
            return None
    return None


def add_png_sbit(png: bytes, bits: int) -> bytes:
    """Encoded PNG bytes with an ``sBIT`` chunk declaring ``bits`` significant bits per channel.

    The chunk goes right after ``IHDR`` (PNG 1.2 §4.2.6); a grey image gets one byte, a colour
    image one per channel. An existing ``sBIT`` chunk is replaced.
    """
    if not png.startswith(_PNG_MAGIC):
        raise ValueError("not PNG data")
    chunks = list(_chunks(png))
    if not chunks or chunks[0][0] != b"IHDR":
        raise ValueError("PNG data without an IHDR chunk first")
    colour_type = chunks[0][2][9]
    channels = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}.get(colour_type, 1)
    body = bytes([bits]) * channels
    chunk = struct.pack(">I", len(body)) + b"sBIT" + body
    chunk += struct.pack(">I", zlib.crc32(b"sBIT" + body) & 0xFFFFFFFF)
    out = bytearray(_PNG_MAGIC)
    for kind, pos, data in chunks:
        if kind == b"sBIT":
            continue
        out += png[pos:pos + 12 + len(data)]
        if kind == b"IHDR":
            out += chunk
    return bytes(out)


def declared_bit_depth(metadata: Mapping | None) -> int | None:
    """``metadata["bit_depth"]`` when a mapping holds one, else None."""
    if isinstance(metadata, Mapping):
        value = metadata.get("bit_depth")
        if value is not None:
            return value
    return None

