"""The worker threads shared by the refinement and the verification, and their row strips.

OpenCV's filters and NumPy's element-wise operations release the GIL but most run on one core,
so :mod:`ocfn.refine` and :mod:`ocfn.verify` cut an image into strips of rows and run the strips
on one pool of threads (one per core, at most 8). A window sum on a strip computed with half a
window of extra rows either side (:func:`halo`) is exactly the whole image's on the strip's own
rows, so results do not depend on the strip height. Each worker thread keeps its own scratch
buffers (:func:`scratch`) between strips.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numpy as np
from numpy.typing import DTypeLike

__all__ = ["halo", "scratch", "shared_pool", "strips"]

_local = threading.local()


@lru_cache(maxsize=1)
def shared_pool() -> ThreadPoolExecutor:
    """The process-wide pool (created on first use)."""
    return ThreadPoolExecutor(max_workers=max(1, min(8, os.cpu_count() or 1)),
                              thread_name_prefix="ocfn-strips")


def strips(height: int, rows: int) -> list[tuple[int, int]]:
    """``[(r0, r1), ...]``: consecutive strips of ``rows`` rows covering ``height`` rows."""
    if rows < 1:
        raise ValueError(f"rows must be >= 1, got {rows}")
    return [(r, min(r + rows, height)) for r in range(0, height, rows)]


def halo(strip: tuple[int, int], height: int, half: int) -> tuple[int, int, int, int]:
    """A strip widened by ``half`` rows either side, clipped to the image.

    Returns
    -------
    (a0, a1, o0, o1)
        The widened rows ``a0:a1``, and the strip's own rows within them, ``o0:o1``.
    """
    r0, r1 = strip
    a0, a1 = max(0, r0 - half), min(height, r1 + half)
    return a0, a1, r0 - a0, r1 - a0


def scratch(name: str, shape: tuple[int, ...], dtype: DTypeLike = np.float32) -> np.ndarray:
    """A per-thread buffer, reused between strips (contents undefined).

    Fresh large arrays cost page faults that, for strip-sized temporaries, take longer than the
    filters that fill them. A buffer is valid until the same thread asks for the same ``name``,
    ``shape`` and ``dtype`` again.
    """
    buffers = getattr(_local, "buffers", None)
    if buffers is None:
        buffers = _local.buffers = {}
    key = (name, shape, np.dtype(dtype).str)
    buf = buffers.get(key)
    if buf is None:
        if len(buffers) > 256:  # many sizes seen (strips of other images): start again
            buffers.clear()
        buf = buffers[key] = np.empty(shape, dtype)
    return buf
