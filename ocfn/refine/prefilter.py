"""The refinement's pre-filter: the same light blur and local-mean removal on both views."""

from __future__ import annotations

import cv2
import numpy as np

from ocfn.errors import FrameError
from ocfn.image import grey
from ocfn.pool import shared_pool
from ocfn.refine.params import RefineParams

__all__ = ["prefilter", "prefilter_pair", "prepare"]


def prefilter(image: np.ndarray, *, sigma: float = 1.0, highpass: int = 15,
              name: str = "view") -> np.ndarray:
    """The refinement's pre-filter of one view: grey float32, Gaussian blur, local mean removed.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3|4)
        A rectified view, any numeric dtype (full bit depth is best).
    sigma : float
        Gaussian pre-blur, px (0 disables).
    highpass : int
        Side of the box whose local mean is subtracted, px (0 disables).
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
    return out


def prefilter_pair(left: np.ndarray, right: np.ndarray, *, sigma: float = 1.0,
                   highpass: int = 15) -> tuple[np.ndarray, np.ndarray]:
    """:func:`prefilter` of both views (on two threads), for ``prefiltered=True`` callers."""
    jobs = [shared_pool().submit(prefilter, image, sigma=sigma, highpass=highpass, name=name)
            for image, name in ((left, "left view"), (right, "right view"))]
    return jobs[0].result(), jobs[1].result()


def prepare(image: np.ndarray, params: RefineParams, name: str, prefiltered: bool) -> np.ndarray:
    """``image`` pre-filtered with ``params``, or checked to be so already (``prefiltered``)."""
    if not prefiltered:
        return prefilter(image, sigma=params.sigma, highpass=params.highpass, name=name)
    image = np.asarray(image)
    if image.ndim != 2 or image.dtype != np.float32:
        raise FrameError(f"{name}: a prefiltered view must be 2-D float32, got {image.dtype} "
                         f"{image.shape}")
    return image

