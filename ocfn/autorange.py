"""The disparity search range found from the images: a coarse pass, then a band with a margin.

When neither the caller nor the calibration gives a working depth range, ``ocfn`` does not
assume one. A coarse SGBM pass runs on both views downsampled (area average) by ``scale`` over
the **whole** disparity interval the calibration allows (:func:`allowed_disparities`): the
calibration's ``disparity_limits_px`` when it has them (a Middlebury ``calib.txt`` gives
``[0, ndisp]``), else from infinity (``d = -doffs``) up to half the view width, at most 512 px.
``scale`` makes the coarse views' longer side about :data:`COARSE_SIDE_PX` and the coarse search
at most :data:`COARSE_MAX_DISPARITIES` wide (1200 px views and 512 px: 1/6). The coarse views
are matched with :func:`ocfn.stereo.compute_disparity_full_width`, so that SGBM's blind band
(its first ``max disparity`` columns) does not hide the left of the scene.

Coarse matches within one coarse pixel of either end of the allowed interval are left out (cost
minima pushed against the ends of the search, not the scene). The rest are cleaned as the
pipeline cleans its own result (:func:`ocfn.clean.valid_regions`, 8-connected): a region must
hold ``min_region_px`` full-resolution pixels, that is ``ceil(min_region_px / scale**2)`` coarse
pixels, or it is dropped. A region confined to the columns left of the largest disparity kept
does not count either: there a left pixel may have no partner in the right view, and the wrong
candidate the matcher gives it is below that disparity. The band is the **extent** of the
matches that survive (no percentile: each region left is one the pipeline would keep),
widened on each side by the coarse pass's own disparity uncertainty,
:data:`COARSE_UNCERTAINTY_PX` coarse pixels (``1.5 * scale`` px): one coarse pixel for the
resolution of the coarse grid (a coarse pixel averages ``scale`` full-resolution columns, over
which the disparity can change by up to ``scale`` px at an edge or on a slant) and half a coarse
pixel for the sub-pixel fit (the parabola through the three costs around the minimum places it
within half a disparity step). The edges are then rounded out to whole pixels (the full search
starts on a whole disparity) and clipped to the allowed interval. The full-resolution search
then runs on that band only, and matches outside it are dropped like those outside a given depth
range. With too few coarse matches the whole allowed interval is searched (at most 512
disparities).

With a depth range given, the same coarse pass measures how much of the scene lies inside it
(``inside_fraction``; :mod:`ocfn.trust` refuses a range that misses the scene).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ocfn.clean import DEFAULT_MIN_REGION_PX, valid_regions
from ocfn.image import grey
from ocfn.rectify import StereoGeometry
from ocfn.stereo import (
    MAX_NUM_DISPARITIES,
    DisparityRange,
    StereoParams,
    compute_disparity_full_width,
)

__all__ = [
    "COARSE_SIDE_PX",
    "COARSE_UNCERTAINTY_PX",
    "AutoRange",
    "allowed_disparities",
    "coarse_disparity",
    "find_search_range",
]

#: the coarse views' longer side, px (1200 px views are matched at 300 px)
COARSE_SIDE_PX = 320
#: the coarse search is at most this many disparities wide (a larger scale otherwise)
COARSE_MAX_DISPARITIES = 96
#: the coarse pass's disparity uncertainty, coarse px: one coarse pixel of grid resolution plus
#: half a disparity step of sub-pixel fit; the band is widened by this times ``scale`` per side
COARSE_UNCERTAINTY_PX = 1.5
#: fewer coarse matches than this (or than 0.5 % of the coarse view) and nothing was found
MIN_COARSE_MATCHES = 50

#: the coarse matcher: SGBM's defaults with a smaller block (textures shrink with the view)
COARSE_PARAMS = StereoParams(block_size=3, speckle_window=25, min_texture=1.0)


@dataclass(frozen=True)
class AutoRange:
    """How the search range was found (what ``summary.json`` records under ``depth_range``).

    Attributes
    ----------
    search : DisparityRange
        The full-resolution search, ``accept_px`` the band (matches outside it are dropped).
    allowed_px : (float, float)
        The disparity interval the calibration allows, px, that the coarse pass searched.
    scale : int
        Downsampling factor of the coarse pass.
    found_px : (float, float) or None
        The extent (smallest, largest disparity, full-resolution px) of the coarse matches kept
        by the cleaning; None when too few matched.
    matches : int
        Number of coarse matches kept.
    min_region_coarse_px : int
        The smallest coarse region kept: ``ceil(min_region_px / scale**2)``.
    time_s : float
        Time of the coarse pass (downsampling, matching, cleaning, extent).
    note : str
        What happened, in words.
    inside_fraction : float or None
        With a given search (a depth range from the caller or the calibration): the fraction of
        the coarse matches kept that lie inside it (within ``1.5 * scale`` px); None otherwise.
    """

    search: DisparityRange
    allowed_px: tuple[float, float]
    scale: int
    found_px: tuple[float, float] | None
    matches: int
    time_s: float
    note: str = ""
    min_region_coarse_px: int = 1
    inside_fraction: float | None = None

    def to_dict(self) -> dict:
        """Plain JSON values."""
        return {
            "allowed_px": [float(v) for v in self.allowed_px],
            "coarse_scale": self.scale,
            "coarse_matches": self.matches,
            "coarse_min_region_px": self.min_region_coarse_px,
            "found_px": [float(v) for v in self.found_px] if self.found_px else None,
            "band_px": [float(v) for v in (self.search.accept_px
                                              or (self.search.min_disparity,
                                                  self.search.max_disparity))],
            "coarse_time_s": self.time_s,
            "coarse_inside_fraction": self.inside_fraction,
            "note": self.note,
        }


def allowed_disparities(geometry: StereoGeometry, metadata: Mapping | None = None
                        ) -> tuple[float, float]:
    """The disparity interval (px) a calibration allows: what the coarse pass searches.

    ``metadata["disparity_limits_px"]`` (``[low, high]``) when present; else from the depth at
    infinity (``d = -doffs``) to ``min(view width / 2, 512)`` px beyond it.
    """
    limits = metadata.get("disparity_limits_px") if isinstance(metadata, Mapping) else None
    if limits is not None:
        try:
            low, high = (float(v) for v in limits)
        except (TypeError, ValueError):
            raise ValueError(f"metadata disparity_limits_px must be [low, high] px, got "
                             f"{limits!r}") from None
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f"metadata disparity_limits_px needs low < high, got {limits!r}")
        return low, high
    low = -float(geometry.doffs_px)
    width = int(geometry.size[0])
    return low, low + float(min(width // 2, MAX_NUM_DISPARITIES))


def _scale_for(size: tuple[int, int], allowed_px: tuple[float, float]) -> int:
    """Downsampling so that the coarse views' longer side is about :data:`COARSE_SIDE_PX` and
    the coarse search at most :data:`COARSE_MAX_DISPARITIES` wide."""
    by_size = round(max(size) / COARSE_SIDE_PX)
    by_search = math.ceil((allowed_px[1] - allowed_px[0]) / COARSE_MAX_DISPARITIES)
    return max(1, by_size, by_search)


def coarse_disparity(left: np.ndarray, right: np.ndarray, allowed_px: tuple[float, float], *,
                     scale: int | None = None,
                     params: StereoParams = COARSE_PARAMS) -> tuple[np.ndarray, int]:
    """SGBM on both views downsampled by ``scale`` over ``allowed_px`` (full-resolution px).

    Returns
    -------
    disparity : ndarray, shape (h, w), float32
        Coarse disparities **in full-resolution px**, NaN where none.
    scale : int
    """
    gl, gr = grey(left, name="left view"), grey(right, name="right view")
    height, width = gl.shape
    if scale is None:
        scale = _scale_for((width, height), allowed_px)
    if scale > 1:
        size = (max(1, width // scale), max(1, height // scale))
        gl = cv2.resize(gl, size, interpolation=cv2.INTER_AREA)
        gr = cv2.resize(gr, size, interpolation=cv2.INTER_AREA)
    lo = math.floor(allowed_px[0] / scale)
    num = 16 * math.ceil((math.ceil(allowed_px[1] / scale) - lo + 1) / 16)
    disparity = compute_disparity_full_width(gl, gr, DisparityRange(lo, num), params)
    disparity *= np.float32(scale)
    return disparity, scale


def _regions_seen_by_both_views(coarse: np.ndarray, kept: np.ndarray, scale: int) -> np.ndarray:
    """Drop the regions that lie wholly in the left strip the right view may not see.

    A left-view pixel in column ``x`` (full-resolution px) whose scene lies at a disparity
    ``d > x`` has no partner in the right view; the matcher can still give it its best wrong
    candidate, which is at most ``x``. With ``d_max`` the largest disparity kept, the columns
    ``x < d_max`` can hold such matches, and they can only be lower than ``d_max``: a region
    confined to that strip does not count, a region that reaches past it does (its pixels beyond
    the strip are seen by both views).
    """
    if not kept.any():
        return kept
    d_max = float(coarse[kept].max())
    n, labels, stats, _ = cv2.connectedComponentsWithStats(kept.view(np.uint8), connectivity=8,
                                                           ltype=cv2.CV_32S)
    # the full-resolution column just right of each region
    right_px = (stats[:, cv2.CC_STAT_LEFT] + stats[:, cv2.CC_STAT_WIDTH]) * scale
    reaches = right_px > d_max
    reaches[0] = False  # background label
    return reaches[np.asarray(labels)]


def find_search_range(left: np.ndarray, right: np.ndarray, geometry: StereoGeometry,
                      metadata: Mapping | None = None, *, margin_px: int = 2,
                      min_region_px: int = DEFAULT_MIN_REGION_PX,
                      given: DisparityRange | None = None) -> AutoRange:
    """The full-resolution search range of a rectified pair, found by a coarse pass.

    Parameters
    ----------
    left, right : ndarray, shape (H, W)
        The rectified views (any dtype :func:`ocfn.image.grey` takes).
    geometry : StereoGeometry
    metadata : mapping, optional
        The calibration's metadata (``disparity_limits_px``).
    margin_px : int
        Disparities added on both sides of the band before rounding out to 16.
    min_region_px : int
        The pipeline's smallest region, full-resolution px: coarse regions smaller than
        ``ceil(min_region_px / scale**2)`` coarse px do not count.
    given : DisparityRange, optional
        A search already chosen (from a depth range): it is kept, and the coarse pass only
        measures how much of the scene lies inside it (``inside_fraction``).

    Returns
    -------
    AutoRange
        When the coarse pass finds too little, the search is the whole allowed interval (at
        most 512 disparities from its low end) and ``found_px`` is None.
    """
    start = time.perf_counter()
    allowed = allowed_disparities(geometry, metadata)
    coarse, scale = coarse_disparity(left, right, allowed)
    # matches on the first or last coarse disparity are cost minima pushed against the ends of
    # the search (on the virtual rig: the vignetting, the same in both views, matched at 0)
    with np.errstate(invalid="ignore"):
        inner = (coarse > allowed[0] + scale) & (coarse < allowed[1] - scale)
    # the pipeline's own cleaning, at the coarse scale: a region of min_region_px full-res px
    min_region_coarse = max(1, math.ceil(min_region_px / scale ** 2))
    kept = _regions_seen_by_both_views(coarse, valid_regions(inner,
                                                             min_region_px=min_region_coarse),
                                       scale)
    values = coarse[kept]
    needed = max(MIN_COARSE_MATCHES, int(0.005 * coarse.size))
    found: tuple[float, float] | None = None
    if values.size >= needed:
        d_lo, d_hi = float(values.min()), float(values.max())
        found = (d_lo, d_hi)
        widen = COARSE_UNCERTAINTY_PX * scale
        band = (max(allowed[0], float(math.floor(d_lo - widen))),
                min(allowed[1], float(math.ceil(d_hi + widen))))
        note = (f"coarse pass at 1/{scale} scale over {allowed[0]:.0f}..{allowed[1]:.0f} px: "
                f"{values.size} matches in regions of >= {min_region_coarse} coarse px, "
                f"between {d_lo:.1f} and {d_hi:.1f} px")
    else:
        band = (allowed[0], min(allowed[1], allowed[0] + MAX_NUM_DISPARITIES - 2 * margin_px - 16))
        note = (f"coarse pass at 1/{scale} scale found only {values.size} matches (need "
                f"{needed}): searching the whole allowed interval")
    common: dict[str, Any] = dict(allowed_px=allowed, scale=scale, found_px=found,
                                  matches=int(values.size), note=note,
                                  min_region_coarse_px=min_region_coarse)
    if given is not None:
        low, high = given.accept_px or (given.min_disparity, given.max_disparity)
        slack = COARSE_UNCERTAINTY_PX * scale
        inside = float(np.mean((values >= low - slack) & (values <= high + slack))) \
            if values.size >= needed else None
        return AutoRange(search=given, time_s=time.perf_counter() - start,
                         inside_fraction=inside, **common)
    elapsed = time.perf_counter() - start
    lo = math.floor(band[0]) - margin_px
    num = 16 * math.ceil((math.ceil(band[1]) + margin_px - lo + 1) / 16)
    num = min(num, MAX_NUM_DISPARITIES)
    search = DisparityRange(lo, num, accept_px=band)
    return AutoRange(search=search, time_s=elapsed, **common)
