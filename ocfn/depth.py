"""Depth from disparity: Z = f·B/δ (the paper's eq. 2).

``f`` is the rectified left camera's focal length in px (``P1[0, 0]``), ``B`` the baseline in mm
(from ``P2``) and ``δ = d + doffs`` the disparity in px, where ``doffs = c_x,right - c_x,left``
is 0 for pairs rectified with ``CALIB_ZERO_DISPARITY`` (Middlebury-style pre-rectified pairs have
their own). Depth is Z along the rectified left camera's optical axis, in mm, on its pixel grid.

Examples
--------
>>> import numpy as np
>>> depth_from_disparity(np.array([[80.0, np.nan, -1.0]]), fx_px=4250.0, baseline_mm=4.0)
array([[212.5,   nan,   nan]], dtype=float32)
"""

from __future__ import annotations

import numpy as np

from ocfn.rectify import StereoGeometry


def _params(geometry, fx_px, baseline_mm, doffs_px) -> tuple[float, float, float]:
    if geometry is not None:
        if fx_px is not None or baseline_mm is not None or doffs_px is not None:
            raise TypeError("give either geometry or fx_px/baseline_mm/doffs_px, not both")
        if not isinstance(geometry, StereoGeometry):
            raise TypeError(f"geometry must be a StereoGeometry, got {type(geometry).__name__}")
        fx_px, baseline_mm, doffs_px = geometry.fx_px, geometry.baseline_mm, geometry.doffs_px
    if fx_px is None or baseline_mm is None:
        raise TypeError("need a geometry, or fx_px and baseline_mm")
    fx_px, baseline_mm = float(fx_px), float(baseline_mm)
    doffs_px = float(doffs_px or 0.0)
    if not (np.isfinite(fx_px) and fx_px > 0 and np.isfinite(baseline_mm) and baseline_mm > 0
            and np.isfinite(doffs_px)):
        raise ValueError(f"need finite fx_px > 0 and baseline_mm > 0, got fx_px={fx_px}, "
                         f"baseline_mm={baseline_mm}, doffs_px={doffs_px}")
    return fx_px, baseline_mm, doffs_px


def depth_from_disparity(disparity: np.ndarray, geometry: StereoGeometry | None = None, *,
                         fx_px: float | None = None, baseline_mm: float | None = None,
                         doffs_px: float | None = None) -> np.ndarray:
    """Depth ``Z = f B / (d + doffs)`` (eq. 2) from a disparity map.

    Parameters
    ----------
    disparity : ndarray, shape (H, W), float, px
        ``x_left - x_right``; NaN (or inf) where unknown.
    geometry : StereoGeometry, optional
        The rectified pair (:attr:`ocfn.rectify.Rectifier.geometry` or
        :func:`ocfn.rectify.rectified_geometry`); or give ``fx_px``, ``baseline_mm`` and
        optionally ``doffs_px`` (default 0).

    Returns
    -------
    depth : ndarray, shape (H, W), float32, mm
        NaN where the disparity is not finite or ``d + doffs <= 0`` (at or beyond infinity).
    """
    f, b, doffs = _params(geometry, fx_px, baseline_mm, doffs_px)
    delta = np.asarray(disparity, dtype=np.float32) + np.float32(doffs)
    out = np.full(delta.shape, np.nan, dtype=np.float32)
    ok = np.isfinite(delta) & (delta > 0)
    np.divide(np.float32(f * b), delta, out=out, where=ok)
    return out


def disparity_from_depth(depth_mm: np.ndarray, geometry: StereoGeometry | None = None, *,
                         fx_px: float | None = None, baseline_mm: float | None = None,
                         doffs_px: float | None = None) -> np.ndarray:
    """The inverse of :func:`depth_from_disparity`: ``d = f B / Z - doffs``.

    Returns
    -------
    disparity : ndarray, float32, px
        NaN where the depth is not finite or ``Z <= 0``.
    """
    f, b, doffs = _params(geometry, fx_px, baseline_mm, doffs_px)
    z = np.asarray(depth_mm, dtype=np.float32)
    out = np.full(z.shape, np.nan, dtype=np.float32)
    ok = np.isfinite(z) & (z > 0)
    np.divide(np.float32(f * b), z, out=out, where=ok)
    out[ok] -= np.float32(doffs)
    return out


__all__ = ["depth_from_disparity", "disparity_from_depth"]
