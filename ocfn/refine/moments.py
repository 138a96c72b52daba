"""Window moments and the per-pixel weighted plane solve of the first-order refinement.

The window fits the linearised targets with ``p0 + p1 t + p2 s`` (``t, s`` in half-windows):
a 3×3 weighted least-squares system per pixel whose entries are window moments of the weights
``sum_W g² {1, t, s, t², ts, s²}`` and of weight × target ``sum_W (g² d - g r) {1, t, s}``.
The moments are separable filters; the system is solved in closed form by cofactors.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import DTypeLike

from ocfn import pool

__all__ = ["WindowMoments", "compact_plane", "solve_plane", "window_sum"]

_MIN_DET = 1e-3  # normalised determinant below which a window's slope is not fixed


def window_sum(image: np.ndarray, window: int, tag: str, normalize: bool = False) -> np.ndarray:
    """The sum (or mean) of ``image`` over a square ``window``, zero outside the image, in a
    per-thread buffer named ``tag``."""
    return cv2.boxFilter(image, -1, (window, window), dst=pool.scratch(tag, image.shape),
                         normalize=normalize, borderType=cv2.BORDER_CONSTANT)


class WindowMoments:
    """Window moments ``sum_W f(x+u, y+v) {1, u, v, u², uv, v²}`` with ``u, v`` in half-windows.

    Separable: one pass along x per power of ``u``, then one along y per power of ``v``, the
    passes along x shared between the moments (1-D ``cv2.filter2D``, zero outside the image).
    """

    def __init__(self, window: int) -> None:
        half = window // 2
        t = (np.arange(-half, half + 1, dtype=np.float32) / max(half, 1))
        self.k0 = np.ones((window, 1), np.float32)
        self.k1 = t[:, None].copy()
        self.k2 = (t * t)[:, None].copy()
        #: the 1-D kernels of the powers 0, 1, 2 (columns: along y)
        self.kernels = (self.k0, self.k1, self.k2)

    def _x(self, src: np.ndarray, p: int, tag: str = "") -> np.ndarray:
        out = pool.scratch(f"mx{p}{tag}", src.shape)
        return cv2.filter2D(src, cv2.CV_32F, self.kernels[p].T, dst=out,
                            borderType=cv2.BORDER_CONSTANT)

    def _y(self, src: np.ndarray, p: int, tag: str) -> np.ndarray:
        out = pool.scratch(f"my{tag}", src.shape)
        return cv2.filter2D(src, cv2.CV_32F, self.kernels[p], dst=out,
                            borderType=cv2.BORDER_CONSTANT)

    def moment(self, src: np.ndarray, px: int, py: int) -> np.ndarray:
        """``sum_W f t**px s**py`` (``px, py`` in 0..2), in a per-thread buffer."""
        return self._y(self._x(src, px), py, f"m{px}{py}")

    def weights(self, src: np.ndarray) -> list[np.ndarray]:
        """``[S1, Su, Sv, Suu, Suv, Svv]`` of ``src`` (per-thread buffers)."""
        x0, x1, x2 = self._x(src, 0), self._x(src, 1), self._x(src, 2)
        return [self._y(x0, 0, "w00"), self._y(x1, 0, "w10"), self._y(x0, 1, "w01"),
                self._y(x2, 0, "w20"), self._y(x1, 1, "w11"), self._y(x0, 2, "w02")]

    def rhs(self, src: np.ndarray) -> list[np.ndarray]:
        """``[S1, Su, Sv]`` of ``src`` (per-thread buffers)."""
        x0, x1 = self._x(src, 0, "r"), self._x(src, 1, "r")
        return [self._y(x0, 0, "r00"), self._y(x1, 0, "r10"), self._y(x0, 1, "r01")]


def solve_plane(m: list[np.ndarray], b: list[np.ndarray], slopes: bool, scratch: bool = True
                 ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray]:
    """Per pixel, the weighted least-squares plane ``p0 + p1 t + p2 s`` from window moments.

    ``m`` are the weight moments (:meth:`WindowMoments.weights`), ``b`` those of weight × target
    (:meth:`WindowMoments.rhs`); all but ``m[0]`` are overwritten, and the results are per-thread
    buffers (valid until the thread's next call). Where the weights are zero,
    ``p0`` is 0 and ``has`` False; where the system is near-singular (texture on one line), the
    constant fit ``S1(wb) / S1(w)`` with zero slopes. Returns ``p0, p1, p2, has`` (``p1, p2``
    None unless ``slopes``). ``scratch=False``: fresh arrays instead of per-thread buffers
    (for the small compacted sets of :func:`compact_plane`, whose sizes vary).
    """
    s1, su, sv, suu, suv, svv = m
    shape = s1.shape

    def buf(name: str, dtype: DTypeLike = np.float32) -> np.ndarray:
        if not scratch:
            return np.empty(shape, dtype)
        return pool.scratch("solve-" + name, shape, dtype)

    has = np.greater(s1, 0, out=buf("has", bool))
    inv = buf("inv")
    inv[...] = 0
    np.divide(1, s1, out=inv, where=has)
    # normalised moments and targets, in place (the inputs are scratch)
    for a in (su, sv, suu, suv, svv, *b):
        a *= inv
    mx, my, mxx, mxy, myy = su, sv, suu, suv, svv
    b0, bx, by = b
    c00 = np.multiply(mxx, myy, out=buf("c00"))
    c00 -= np.square(mxy, out=inv)
    c01 = np.multiply(mxy, my, out=buf("c01"))
    c01 -= np.multiply(mx, myy, out=inv)
    c02 = np.multiply(mx, mxy, out=buf("c02"))
    c02 -= np.multiply(mxx, my, out=inv)
    det = np.multiply(mx, c01, out=buf("det"))
    det += c00
    det += np.multiply(my, c02, out=inv)
    good = np.greater(det, _MIN_DET, out=buf("good", bool))
    good &= has
    bad = np.logical_not(good, out=buf("bad", bool))
    rdet = np.divide(1, det, out=det, where=good)
    rdet[bad] = 0
    p0 = np.multiply(b0, c00, out=buf("p0"))
    p0 += np.multiply(bx, c01, out=inv)
    p0 += np.multiply(by, c02, out=inv)
    p0 *= rdet
    np.copyto(p0, b0, where=bad)  # constant fit (0 where there is no weight)
    if not slopes:
        return p0, None, None, has
    # cofactors c11 = myy - my², c12 = mx my - mxy, c22 = mxx - mx² (c00 reused as scratch)
    c12 = np.multiply(mx, my, out=c00)
    c12 -= mxy
    p1 = np.multiply(c01, b0, out=buf("p1"))
    p1 += np.multiply(c12, by, out=inv)
    p2 = np.multiply(c02, b0, out=buf("p2"))
    p2 += np.multiply(c12, bx, out=inv)
    np.multiply(my, my, out=inv)
    np.subtract(myy, inv, out=inv)
    inv *= bx
    p1 += inv
    p1 *= rdet
    np.multiply(mx, mx, out=inv)
    np.subtract(mxx, inv, out=inv)
    inv *= by
    p2 += inv
    p2 *= rdet
    return p0, p1, p2, has



def compact_plane(moments: WindowMoments, gg: np.ndarray, num: np.ndarray,
                  span: tuple[int, int, int, int], half: int, needed: np.ndarray,
                  inside: np.ndarray, planar: np.ndarray, slope_x: np.ndarray,
                  slope_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pass of ``model="affine"`` on one strip: the plane only where it is used.

    The window's constant fit ``S1(wb) / S1(w)`` on the whole strip, and the plane (its centre
    value where ``planar``, its slopes for the shifted windows) only on the pixels of ``needed``
    that can be refined (``inside``), compacted: the passes along x on the strip, those along y
    gathered at those pixels. The same moments and the same 3×3 solve as on the whole strip,
    summed in another order, so the result is the same bit for bit.

    Parameters
    ----------
    moments : WindowMoments
    gg, num : ndarray, shape (a1 - a0, W), float32
        The weights and weight × target on the strip widened by ``half`` rows either side
        (:func:`ocfn.pool.halo`).
    span : (a0, a1, o0, o1)
        The widened rows in the image and the strip's own rows within them.
    half : int
        Half the window, px.
    needed, inside, planar : ndarray, shape (r1 - r0, W), bool
        On the strip's own rows.
    slope_x, slope_y : ndarray, shape (r1 - r0, W), float32
        Written: the plane's slopes (px/px) where it is computed, 0 elsewhere.

    Returns
    -------
    step, has : ndarray, shape (r1 - r0, W)
        The window's fitted centre value (per-thread buffer) and where the window has weight.
    """
    a0, a1, o0, o1 = span
    w = gg.shape[1]
    r0 = a0 + o0
    rows = o1 - o0 + 2 * half
    top = a0 - (r0 - half)  # zero rows above the image (BORDER_CONSTANT)
    shape = (a1 - a0, w)
    srcs = ((gg, 0, "g0"), (num, 0, "n0"), (gg, 1, "g1"), (gg, 2, "g2"), (num, 1, "n1"))
    padded = {}

    def along_x(j: int) -> np.ndarray:
        src, p, tag = srcs[j]
        buf = pool.scratch("p-" + tag, (rows, w))
        if top or rows - top != shape[0]:
            buf[:top] = 0
            buf[top + shape[0]:] = 0
        view = buf[top:top + shape[0]]
        out = cv2.filter2D(src, cv2.CV_32F, moments.kernels[p].T, dst=view,
                           borderType=cv2.BORDER_CONSTANT)
        if out is not view:  # OpenCV gave a new array: keep the values in the buffer
            view[...] = out
        padded[tag] = buf
        return view

    x0g, x0n = along_x(0), along_x(1)
    s1 = cv2.filter2D(x0g, cv2.CV_32F, moments.k0, dst=pool.scratch("mym00", shape),
                      borderType=cv2.BORDER_CONSTANT)[o0:o1]
    b0 = cv2.filter2D(x0n, cv2.CV_32F, moments.k0, dst=pool.scratch("myr00", shape),
                      borderType=cv2.BORDER_CONSTANT)[o0:o1]
    has = np.greater(s1, 0, out=pool.scratch("u-has", s1.shape, bool))
    inv = pool.scratch("u-inv", s1.shape)
    inv[...] = 0
    np.divide(1, s1, out=inv, where=has)
    step = np.multiply(b0, inv, out=pool.scratch("u-step", s1.shape))
    sel = np.logical_and(needed, has, out=pool.scratch("u-sel", s1.shape, bool))
    sel &= inside
    slope_x[...] = 0
    slope_y[...] = 0
    at = np.flatnonzero(sel)  # in the strip
    if at.size == 0:
        return step, has
    for j in range(2, 5):
        along_x(j)
    # The passes along y on the strip's columns that hold such a pixel, gathered into a
    # (rows + 2 half, K) array (K padded to whole SIMD widths, so that every column takes
    # the same code path): each column's filter is exactly the strip's.
    used = np.flatnonzero(sel.any(axis=0))
    count = used.size
    cols = -(-count // 16) * 16
    where_col = np.zeros(w, np.intp)
    where_col[used] = np.arange(count)
    ys, xs = np.divmod(at, w)
    picks = (ys + half) * cols + where_col[xs]  # flat, in the filtered (rows + 2 half, K)

    def along_y(tag: str, ps: tuple[int, ...]) -> list[np.ndarray]:
        gathered = np.zeros((rows, cols), np.float32)
        np.take(padded[tag], used, axis=1, out=gathered[:, :count])
        return [cv2.filter2D(gathered, cv2.CV_32F, moments.kernels[p],
                             borderType=cv2.BORDER_CONSTANT).reshape(-1).take(picks)
                for p in ps]

    sv, svv = along_y("g0", (1, 2))
    su, suv = along_y("g1", (0, 1))
    (suu,) = along_y("g2", (0,))
    (bv,) = along_y("n0", (1,))
    (bu,) = along_y("n1", (0,))
    m = [s1.reshape(-1).take(at), su, sv, suu, suv, svv]
    b = [b0.reshape(-1).take(at), bu, bv]
    p0, p1, p2, _ = solve_plane(m, b, True, scratch=False)
    assert p1 is not None and p2 is not None  # slopes=True
    flat_step = step.reshape(-1)
    np.copyto(p0, flat_step.take(at), where=~planar.reshape(-1).take(at))
    flat_step[at] = p0
    slope_x.reshape(-1)[at] = p1 * (1 / max(half, 1))
    slope_y.reshape(-1)[at] = p2 * (1 / max(half, 1))
    return step, has
