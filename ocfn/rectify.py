"""Stereo rectification, computed once per calibration and cached.

:class:`Rectifier` runs ``cv2.stereoRectify`` (``CALIB_ZERO_DISPARITY``) and
``cv2.initUndistortRectifyMap`` once and keeps the fixed-point ``CV_16SC2`` maps, the fastest form
for ``cv2.remap``. :func:`get_rectifier` returns the cached instance for a calibration (keyed on
its geometry, not its metadata). :class:`StereoGeometry` is what stereo matching and depth need
from the rectified pair (``fx`` in px, baseline in mm, the principal-point offset ``doffs``);
:func:`rectified_geometry` builds it for a pair that is already rectified (Middlebury-like data).

Choice of ``alpha`` (the free scaling of ``stereoRectify``): 0, so every rectified pixel maps to
real sensor data. With ``alpha=1`` the corners of the rectified views are black wherever
distortion or rotation pulls the image in, and those uniform borders make spurious SGBM matches
and bias the fusion's scale fit; the price of 0 is a few edge pixels of field of view.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from ocfn.calibration import Calibration
from ocfn.errors import CalibrationError, FrameError

DEFAULT_ALPHA = 0.0
_CACHE_SIZE = 8


@dataclass(frozen=True)
class StereoGeometry:
    """The rectified pair's geometry: what disparity search and depth need.

    Attributes
    ----------
    size : tuple of int, (w, h)
        Size of each rectified view, px.
    fx_px : float
        Focal length of the rectified left camera, px (``P1[0, 0]``).
    baseline_mm : float
        Distance between the rectified camera centres, mm (``-P2[0, 3] / P2[0, 0]``).
    doffs_px : float
        ``c_x,right - c_x,left`` of the rectified views, px (0 for ``CALIB_ZERO_DISPARITY``);
        depth is ``fx * B / (d + doffs)`` for a disparity ``d = x_left - x_right``.
    P1, P2 : ndarray, shape (3, 4), float64
        Projection matrices of the rectified left and right cameras.
    """

    size: tuple[int, int]
    fx_px: float
    baseline_mm: float
    doffs_px: float
    P1: np.ndarray
    P2: np.ndarray

    def disparity_for_depth(self, depth_mm: float | np.ndarray) -> float | np.ndarray:
        """The disparity ``fx * B / Z - doffs`` in px at depth ``Z`` (mm)."""
        return self.fx_px * self.baseline_mm / np.asarray(depth_mm, dtype=np.float64) \
            - self.doffs_px


def _check_horizontal(cal: Calibration) -> None:
    tx, ty, tz = cal.T
    if abs(tx) < max(abs(ty), abs(tz)):
        raise CalibrationError(
            f"calibration key 'T': the baseline {cal.T.tolist()} mm is not mostly along x; "
            "only side-by-side (horizontal) stereo is supported")
    if tx >= 0:
        raise CalibrationError(
            f"calibration key 'T': T[0] = {tx} mm must be negative (the right view's camera "
            "lies at +x of the left one, X_right = R @ X_left + T)")


class Rectifier:
    """Rectification maps and projection matrices for one calibration.

    Parameters
    ----------
    cal : Calibration
    alpha : float
        ``stereoRectify``'s free scaling in [0, 1] (default 0: no invalid pixels, see the module
        notes).
    interpolation : int
        ``cv2.remap`` interpolation (default ``cv2.INTER_LINEAR``).

    Attributes
    ----------
    R1, R2 : ndarray, shape (3, 3)
        Rotations from each original camera to its rectified camera.
    P1, P2 : ndarray, shape (3, 4)
        Projections of the rectified cameras (px); ``P2[0, 3] = -fx * B``.
    Q : ndarray, shape (4, 4)
        The disparity-to-depth matrix of ``stereoRectify``.
    size : tuple of int, (w, h)
        Size of each rectified view: the left ROI's size.
    geometry : StereoGeometry
    valid_roi_left, valid_roi_right : tuple of int, (x, y, w, h)
        Where each rectified view holds only valid pixels.
    """

    def __init__(self, cal: Calibration, *, alpha: float = DEFAULT_ALPHA,
                 interpolation: int = cv2.INTER_LINEAR) -> None:
        if not isinstance(cal, Calibration):
            raise TypeError(f"Rectifier needs a Calibration, got {type(cal).__name__}")
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {alpha}")
        _check_horizontal(cal)
        self.calibration = cal
        self.alpha = float(alpha)
        self.interpolation = interpolation
        size = cal.left.size
        R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(
            cal.left.K, cal.left.dist, cal.right.K, cal.right.dist, size, cal.R,
            cal.T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=self.alpha,
            newImageSize=size)
        self.R1, self.R2, self.P1, self.P2, self.Q = R1, R2, P1, P2, Q
        for arr in (R1, R2, P1, P2, Q):
            arr.setflags(write=False)
        self.size = size
        self.valid_roi_left = tuple(int(v) for v in roi1)
        self.valid_roi_right = tuple(int(v) for v in roi2)
        self._maps = []
        for view, Rr, Pr in ((cal.left, R1, P1), (cal.right, R2, P2)):
            m1, m2 = cv2.initUndistortRectifyMap(view.K, view.dist, Rr, Pr, size, cv2.CV_16SC2)
            self._maps.append((m1, m2))
        fx = float(P1[0, 0])
        self.geometry = StereoGeometry(
            size=size, fx_px=fx, baseline_mm=float(-P2[0, 3] / P2[0, 0]),
            doffs_px=float(P2[0, 2] - P1[0, 2]), P1=P1, P2=P2)

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Undistort and rectify a pair of views.

        Parameters
        ----------
        left, right : ndarray, shape (h, w) or (h, w, C), uint8, uint16 or float32
            The views as cut from the raw frame (:func:`ocfn.calibration.split_views`), each the
            size of its ROI. Float views must be finite.

        Returns
        -------
        left_r, right_r : ndarray, shape (H, W[, C]), the input dtype
            The rectified views, ``(W, H) == self.size``.

        Raises
        ------
        FrameError
            A view's size differs from its ROI, the dtype is unsupported, or a float view holds
            NaN or inf.
        """
        out = []
        for name, img, view, (m1, m2) in (("left", left, self.calibration.left, self._maps[0]),
                                         ("right", right, self.calibration.right, self._maps[1])):
            img = np.asarray(img)
            if img.ndim not in (2, 3):
                raise FrameError(f"{name} view must be 2-D or 3-D, got shape {img.shape}")
            if img.dtype not in (np.uint8, np.uint16, np.float32):
                raise FrameError(f"{name} view must be uint8, uint16 or float32, got {img.dtype}")
            h, w = img.shape[:2]
            if (w, h) != view.size:
                raise FrameError(f"{name} view is {w}x{h} px but its calibration ROI is "
                                 f"{view.size[0]}x{view.size[1]} px")
            if img.dtype == np.float32 and not np.isfinite(img).all():
                raise FrameError(f"{name} view holds NaN or inf values")
            out.append(cv2.remap(np.ascontiguousarray(img), m1, m2, self.interpolation,
                                 borderMode=cv2.BORDER_CONSTANT))
        return out[0], out[1]


def rectified_geometry(cal: Calibration) -> StereoGeometry:
    """The geometry of a pair that is *already* rectified (no maps are applied).

    ``P1 = K_left [I | 0]`` and ``P2 = K_right [I | -B e_x]``; ``doffs = c_x,right - c_x,left``
    (Middlebury's ``doffs``) so that depth is ``fx * B / (d + doffs)``.

    Raises
    ------
    CalibrationError
        The views differ in size or focal length, or the baseline is not along x.
    """
    _check_horizontal(cal)
    Kl, Kr = cal.left.K, cal.right.K
    if cal.left.size != cal.right.size:
        raise CalibrationError(
            f"calibration keys 'left.roi'/'right.roi': a rectified pair needs equal view sizes, "
            f"got {cal.left.size} and {cal.right.size}")
    if abs(Kl[0, 0] - Kr[0, 0]) > 1e-6 * Kl[0, 0] or abs(Kl[1, 2] - Kr[1, 2]) > 1e-3:
        raise CalibrationError(
            "calibration keys 'left.K'/'right.K': a rectified pair needs equal fx and c_y, got "
            f"fx {Kl[0, 0]} / {Kr[0, 0]}, c_y {Kl[1, 2]} / {Kr[1, 2]}")
    B = cal.baseline_mm
    P1 = np.hstack([Kl, np.zeros((3, 1))])
    P2 = np.hstack([Kr, Kr @ np.array([[-B], [0.0], [0.0]])])
    for arr in (P1, P2):
        arr.setflags(write=False)
    return StereoGeometry(size=cal.left.size, fx_px=float(Kl[0, 0]), baseline_mm=B,
                          doffs_px=float(Kr[0, 2] - Kl[0, 2]), P1=P1, P2=P2)


_cache: OrderedDict[tuple, Rectifier] = OrderedDict()
_cache_lock = threading.Lock()

log = logging.getLogger(__name__)


def get_rectifier(cal: Calibration, *, alpha: float = DEFAULT_ALPHA,
                  interpolation: int = cv2.INTER_LINEAR) -> Rectifier:
    """The :class:`Rectifier` for ``cal``, computed on first use and then reused.

    The cache holds the last few calibrations, keyed on :meth:`Calibration.geometry_key` (so a
    change of ``metadata`` alone does not recompute the maps).
    """
    key = (cal.geometry_key(), float(alpha), int(interpolation))
    with _cache_lock:
        rect = _cache.get(key)
        if rect is not None:
            _cache.move_to_end(key)
            return rect
    began = time.perf_counter()
    rect = Rectifier(cal, alpha=alpha, interpolation=interpolation)
    log.debug("rectification maps for %dx%d px views computed in %.3f s (not cached before)",
              *rect.geometry.size, time.perf_counter() - began)
    with _cache_lock:
        _cache[key] = rect
        while len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)
    return rect


def clear_cache() -> None:
    """Forget every cached :class:`Rectifier`."""
    with _cache_lock:
        _cache.clear()


__all__ = [
    "DEFAULT_ALPHA",
    "Rectifier",
    "StereoGeometry",
    "clear_cache",
    "get_rectifier",
    "rectified_geometry",
]
