"""The refinement's pre-filter: a light blur, local-mean removal and (optionally) local-contrast
equalisation, alike on both views or, on a slanted surface, with the right view's kernels
following the slant's warp."""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from ocfn.errors import FrameError
from ocfn.image import grey
from ocfn.pool import shared_pool
from ocfn.refine.params import RefineParams

__all__ = ["equalise_contrast", "prefilter", "prefilter_pair", "prepare", "warped_kernels",
           "warped_prefilter"]


def prefilter(image: np.ndarray, *, sigma: float = 1.0, highpass: int = 15,
              normalise: bool = False, name: str = "view") -> np.ndarray:
    """The refinement's pre-filter of one view: grey float32, Gaussian blur, local mean removed
    and, with ``normalise``, the local contrast equalised.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3|4)
        A rectified view, any numeric dtype (full bit depth is best).
    sigma : float
        Gaussian pre-blur, px (0 disables).
    highpass : int
        Side of the box whose local mean is subtracted, px (0 disables).
    normalise : bool
        With ``highpass``: divide the result by its own root mean square over the same box,
        so that the data term is the zero-mean normalised SSD of image correlation, blind to a
        contrast (gain) that varies slowly between the views (:func:`equalise_contrast`).
    name : str
        What to call the image in error messages.

    Returns
    -------
    ndarray, shape (H, W), float32

    Raises
    ------
    FrameError
        Not a 2-D numeric image, or NaN/inf values.
    """
    image = np.asarray(image)
    image = grey(image, name=name) if image.ndim == 3 else image
    if image.ndim != 2 or image.dtype.kind not in "uif":
        raise FrameError(f"{name}: must be a 2-D numeric image, got {image.dtype} {image.shape}")
    out: np.ndarray = image.astype(np.float32)
    if image.dtype.kind == "f" and not np.isfinite(out).all():
        raise FrameError(f"{name}: holds NaN or inf values")
    if sigma > 0:
        out = cv2.GaussianBlur(out, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    if highpass:
        out -= cv2.blur(out, (highpass, highpass), borderType=cv2.BORDER_REFLECT)
        if normalise:
            out = equalise_contrast(out, highpass)
    return out


#: the local RMS is floored at this fraction of the view's own (a view flat over a box)
_FLAT = 1e-3


def equalise_contrast(filtered: np.ndarray, box: int | np.ndarray) -> np.ndarray:
    """``filtered`` (zero-mean over ``box``) over its local root mean square, float32.

    The root mean square over the ``box`` (its side in px, or a normalised kernel such as
    :func:`warped_kernels`' box), floored at ``_FLAT`` of the whole view's: the result has unit
    contrast everywhere the view has any, so two views that differ by a gain varying slowly
    against the box come out alike.
    """
    power = np.square(filtered)
    if isinstance(box, np.ndarray):
        local = cv2.filter2D(power, cv2.CV_32F, box, borderType=cv2.BORDER_REFLECT)
    else:
        local = cv2.blur(power, (box, box), borderType=cv2.BORDER_REFLECT)
    whole = float(np.mean(power, dtype=np.float64))
    if whole <= 0:
        return filtered
    np.maximum(local, np.float32(_FLAT ** 2 * whole), out=local)
    np.sqrt(local, out=local)
    np.divide(filtered, local, out=local)
    return local


def _to_left(u: np.ndarray, v: np.ndarray, slope_x: float, slope_y: float
             ) -> tuple[np.ndarray, np.ndarray]:
    # the left-view offsets that right-view offsets (u, v) stand for on the plane
    # d = d0 + slope_x u + slope_y v: u_right = u_left (1 - slope_x) - slope_y v
    return (u + slope_y * v) / (1.0 - slope_x), v


@lru_cache(maxsize=512)
def warped_kernels(slope_x: float, slope_y: float, *, sigma: float = 1.0, highpass: int = 15,
                   supersample: int = 8) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The pre-filter's two kernels for the right view of a plane of slope (∂d/∂x, ∂d/∂y).

    On a plane ``d = d0 + gx u + gy v`` the left offset ``(u, v)`` lands at the right offset
    ``(u (1 - gx) - gy v, v)``: the right view is the left one compressed along x by
    ``1 - gx`` and sheared by ``gy``. A filter applied alike to both views does not commute with
    that warp; these kernels are the left view's (the Gaussian of ``sigma`` and the
    ``highpass`` box) mapped through it, so that the right view filtered with them matches the
    left view filtered with :func:`prefilter` at the plane's match.

    Parameters
    ----------
    slope_x, slope_y : float
        The plane's ``∂d/∂x`` and ``∂d/∂y``, px/px (``slope_x < 1``).
    sigma, highpass : float, int
        As :func:`prefilter`.
    supersample : int
        Samples per pixel and axis with which the box's warped outline is integrated.

    Returns
    -------
    gauss, box : ndarray (float32, odd square, sum 1, read-only: cached) or None where that
        stage is off
    """
    if not slope_x < 1.0:
        raise ValueError(f"slope_x must be below 1 px/px (the surface would hide itself from "
                         f"the right view), got {slope_x}")
    reach = abs(1.0 - slope_x) + abs(slope_y)  # how far one left px reaches on the right
    gauss = box = None
    if sigma > 0:
        half = max(1, math.ceil(4.0 * sigma * reach))
        v, u = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
        ul, vl = _to_left(u, v, slope_x, slope_y)
        kernel = np.exp(-(ul ** 2 + vl ** 2) / (2.0 * sigma ** 2))
        gauss = (kernel / kernel.sum()).astype(np.float32)
    if highpass:
        half = math.ceil(0.5 * highpass * reach) + 1
        v, u = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
        step = (np.arange(supersample) + 0.5) / supersample - 0.5
        # every pixel's supersample x supersample points at once: (K, K, s, s)
        ul, vl = _to_left(u[:, :, None, None] + step[None, None, None, :],
                          v[:, :, None, None] + step[None, None, :, None], slope_x, slope_y)
        hits = ((np.abs(ul) <= highpass / 2) & (np.abs(vl) <= highpass / 2)).sum(axis=(2, 3))
        box = (hits / hits.sum()).astype(np.float32)
    for kernel in (gauss, box):
        if kernel is not None:
            kernel.flags.writeable = False  # cached: shared between calls
    return gauss, box


def warped_prefilter(image: np.ndarray, slope_x: float, slope_y: float, *, sigma: float = 1.0,
                     highpass: int = 15, normalise: bool = False,
                     name: str = "view") -> np.ndarray:
    """The right view pre-filtered with :func:`warped_kernels` of the slope (float32).

    The same blur, local-mean removal and contrast equalisation as :func:`prefilter`, each
    kernel mapped through the warp of a plane with slopes ``slope_x`` (∂d/∂x) and ``slope_y``
    (∂d/∂y), px/px. At zero slope it is :func:`prefilter` to float32 rounding (a direct 2-D
    filter, not separable passes).
    """
    out = prefilter(image, sigma=0.0, highpass=0, name=name)
    gauss, box = warped_kernels(slope_x, slope_y, sigma=sigma, highpass=highpass)
    if gauss is not None:
        out = cv2.filter2D(out, cv2.CV_32F, gauss, borderType=cv2.BORDER_REFLECT)
    if box is not None:
        out -= cv2.filter2D(out, cv2.CV_32F, box, borderType=cv2.BORDER_REFLECT)
        if normalise:
            out = equalise_contrast(out, box)
    return out


def prefilter_pair(left: np.ndarray, right: np.ndarray, *, sigma: float = 1.0,
                   highpass: int = 15, normalise: bool = False
                   ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`prefilter` of both views (on two threads), for ``prefiltered=True`` callers."""
    jobs = [shared_pool().submit(prefilter, image, sigma=sigma, highpass=highpass,
                                 normalise=normalise, name=name)
            for image, name in ((left, "left view"), (right, "right view"))]
    return jobs[0].result(), jobs[1].result()


def prepare(image: np.ndarray, params: RefineParams, name: str, prefiltered: bool) -> np.ndarray:
    """``image`` pre-filtered with ``params``, or checked to be so already (``prefiltered``)."""
    if not prefiltered:
        return prefilter(image, sigma=params.sigma, highpass=params.highpass,
                         normalise=params.normalise, name=name)
    image = np.asarray(image)
    if image.ndim != 2 or image.dtype != np.float32:
        raise FrameError(f"{name}: a prefiltered view must be 2-D float32, got {image.dtype} "
                         f"{image.shape}")
    return image

