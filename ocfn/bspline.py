"""The interpolating cubic B-spline along x: kernel, coefficients, value and derivative.

The sub-pixel refinement (:mod:`ocfn.refine`) resamples the right view at ``x - d`` for
arbitrary real ``d``. ``cv2.remap`` quantises positions to 1/32 px, which would bias the
disparity by up to ~0.03 px, so the view is interpolated here exactly with the cubic B-spline:

* the **prefilter** turns samples into spline coefficients ``c`` (the causal/anti-causal
  recursion with pole ``sqrt(3) - 2``, as a symmetric FIR truncated at 12 taps, where
  ``|pole|**12 = 1.4e-7``), so that the spline passes through the samples;
* on ``[n, n + 1]`` the spline is a cubic polynomial ``a0 + a1 f + a2 f**2 + a3 f**3`` whose
  coefficients are fixed combinations of ``c[n-1..n+2]`` (:data:`BASIS`); four coefficient
  images are computed once per view, gathered at the integer part and evaluated by Horner's
  rule at the fractional part, which also gives the derivative exactly.

Borders are reflected (``cv2.BORDER_REFLECT``: ``cba|abc``, SciPy's ``mode="reflect"``).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

__all__ = ["BASIS", "POLE", "PREFILTER", "REACH", "coefficients", "coefficients_into", "evaluate",
           "prefiltered", "row_coordinates"]

#: pole of the cubic B-spline's prefilter
POLE = float(np.sqrt(3.0) - 2.0)
_TAPS = 12


def _prefilter_kernel() -> np.ndarray:
    n = np.arange(-_TAPS, _TAPS + 1)
    k = POLE ** np.abs(n)
    return (k / k.sum()).astype(np.float32)[None, :]


#: the prefilter as a (1, 25) float32 FIR kernel along x (sums to one)
PREFILTER = _prefilter_kernel()
#: columns from a sub-image's side beyond which its coefficients are the whole image's
REACH = _TAPS + 2
#: polynomial coefficients a0..a3 on [n, n+1] from the spline coefficients c[n-1..n+2]
BASIS = np.array([[1, 4, 1, 0], [-3, 0, 3, 0], [3, -6, 3, 0], [-1, 3, -3, 1]],
                 dtype=np.float32) / 6.0


def prefiltered(image: np.ndarray, dst: np.ndarray | None = None) -> np.ndarray:
    """The spline coefficients ``c`` of every row of ``image`` (float32, along x only)."""
    return cv2.filter2D(image, cv2.CV_32F, PREFILTER, dst=dst, borderType=cv2.BORDER_REFLECT)


def coefficients_into(image: np.ndarray, out: list[np.ndarray]) -> None:
    """:func:`coefficients` written into the four arrays of ``out`` (same shape as ``image``).

    Every filter runs along x only, so a strip of rows gives exactly the whole image's result
    on those rows.
    """
    c = prefiltered(image)
    for j, a in enumerate(out):
        cv2.filter2D(c, cv2.CV_32F, BASIS[j][None, :], dst=a, anchor=(1, 0),
                     borderType=cv2.BORDER_REFLECT)


def coefficients(image: np.ndarray) -> list[np.ndarray]:
    """Per-pixel cubic coefficients of the interpolating B-spline along x.

    Parameters
    ----------
    image : ndarray, shape (H, W), float32

    Returns
    -------
    list of 4 ndarray, shape (H, W), float32
        ``a0..a3`` such that the spline at ``x = n + f`` (``0 <= f <= 1``) is
        ``a0[n] + a1[n] f + a2[n] f**2 + a3[n] f**3``.
    """
    image = np.asarray(image, dtype=np.float32)
    out = [np.empty_like(image) for _ in range(4)]
    coefficients_into(image, out)
    return out


def evaluate(coeffs: list[np.ndarray], n: np.ndarray, f: np.ndarray, rows: np.ndarray,
             out: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The spline and its x-derivative at ``(n + f, rows)``.

    Parameters
    ----------
    coeffs : list of 4 ndarray, float32
        From :func:`coefficients`.
    n : ndarray, float32
        Integer part of x (whole numbers), any shape ``S``; clamped into the image.
    f : ndarray, float32, shape S
        Fractional part, in [0, 1].
    rows : ndarray, float32, shape S
        Row of every sample (whole numbers).
    out : list of 5 ndarray, float32, shape S, optional
        Scratch: the gathered coefficients in the first four, the value in the fifth (the
        derivative is returned in the fourth).

    Returns
    -------
    value, derivative : ndarray, float32, shape S
        Evaluated by Horner's rule: exact to float32 rounding.
    """
    bufs: list[np.ndarray | None] = [*out] if out else [None] * 5
    gathered: list[np.ndarray] = [cv2.remap(c, n, rows, cv2.INTER_NEAREST, dst=o,
                                            borderMode=cv2.BORDER_REPLICATE)
                                  for c, o in zip(coeffs, bufs[:4], strict=True)]
    a0, a1, a2, a3 = gathered
    value: np.ndarray = np.multiply(a3, f, out=bufs[4])
    value += a2
    value *= f
    value += a1
    value *= f
    value += a0
    slope = a3
    slope *= f
    slope *= 3
    slope += a2
    slope += a2
    slope *= f
    slope += a1
    return value, slope


@lru_cache(maxsize=4)
def row_coordinates(h: int, w: int) -> np.ndarray:
    """The row coordinate of every pixel of an ``h × w`` image, float32 (read-only, cached per
    size): the ``rows`` of :func:`evaluate` and the y map of ``cv2.remap`` along x."""
    rows = np.ascontiguousarray(np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)))
    rows.setflags(write=False)
    return rows
