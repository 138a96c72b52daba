"""Cleaning the stereo result: drop small connected regions of valid pixels.

As the paper does with MATLAB's ``bwconncomp``: the valid mask is split into 8-connected
components (``cv2.connectedComponentsWithStats``) and every component smaller than
``min_region_px`` (200 by default) is removed. Small islands are mostly mismatches: true surfaces
give large connected regions.

Examples
--------
>>> import numpy as np
>>> d = np.full((20, 20), np.nan, np.float32); d[:15, :15] = 50; d[18, 18] = 60
>>> out = remove_small_regions(d, min_region_px=200)
>>> int(np.isfinite(out).sum())
225
"""

from __future__ import annotations

import cv2
import numpy as np

DEFAULT_MIN_REGION_PX = 200


def valid_regions(valid: np.ndarray, *, min_region_px: int = DEFAULT_MIN_REGION_PX,
                  connectivity: int = 8) -> np.ndarray:
    """Keep only the connected components of a mask with at least ``min_region_px`` pixels.

    Parameters
    ----------
    valid : ndarray, shape (H, W), bool
    min_region_px : int
        Smallest component kept, px (0 or 1 keeps everything).
    connectivity : int
        8 (default, as ``bwconncomp``) or 4.

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    valid = np.asarray(valid, dtype=bool)
    if valid.ndim != 2:
        raise ValueError(f"valid must be a 2-D mask, got shape {valid.shape}")
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
    if min_region_px < 0:
        raise ValueError(f"min_region_px must be >= 0, got {min_region_px}")
    if min_region_px <= 1 or not valid.any():
        return valid.copy()
    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        valid.view(np.uint8), connectivity=connectivity, ltype=cv2.CV_32S)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_region_px
    keep[0] = False  # background label
    return keep[np.asarray(labels)]


def remove_small_regions(values: np.ndarray, *, min_region_px: int = DEFAULT_MIN_REGION_PX,
                         connectivity: int = 8) -> np.ndarray:
    """Set to NaN every finite value outside a large enough connected region.

    Parameters
    ----------
    values : ndarray, shape (H, W), float
        A disparity or depth map, NaN where unknown.
    min_region_px, connectivity
        See :func:`valid_regions`.

    Returns
    -------
    ndarray, shape (H, W), float32
        A copy with the small regions removed.
    """
    values = np.asarray(values)
    if values.ndim != 2:
        raise ValueError(f"values must be a 2-D map, got shape {values.shape}")
    out = values.astype(np.float32, copy=True)
    keep = valid_regions(np.isfinite(out), min_region_px=min_region_px,
                         connectivity=connectivity)
    out[~keep] = np.nan
    return out


__all__ = ["DEFAULT_MIN_REGION_PX", "remove_small_regions", "valid_regions"]
