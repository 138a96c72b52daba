"""The pipeline's decisions around its numerical stages (:mod:`ocfn.pipeline`).

:func:`search_range` chooses the disparity search (the option, the calibration's metadata, or
found by the coarse pass of :mod:`ocfn.autorange`), :func:`bit_depth` the views' bit depth, and
:func:`judge` the fused result's trust (its fit quality and the checks of :mod:`ocfn.trust`).
"""

from __future__ import annotations

import logging
from typing import Any, cast

import numpy as np

from ocfn.autorange import find_search_range
from ocfn.calibration import Calibration
from ocfn.errors import OcfnError
from ocfn.fusion import FusionResult
from ocfn.image import declared_bit_depth, resolve_bit_depth
from ocfn.rectify import StereoGeometry
from ocfn.stereo import DisparityRange, disparity_range
from ocfn.trust import Assessment, assess, fit_quality

__all__ = ["bit_depth", "judge", "search_range"]

log = logging.getLogger(__name__)


def search_range(
    left: np.ndarray,
    right: np.ndarray,
    geometry: StereoGeometry,
    calibration: Calibration,
    depth_range_mm: Any,
    min_region_px: int,
) -> tuple[DisparityRange, dict]:
    """The disparity search and how it was chosen: the option (``depth_range_mm``: (near, far)
    mm, ``"auto"`` or None), the calibration, or found by the coarse pass."""
    chosen = depth_range_mm
    metadata = calibration.metadata
    if chosen is None and metadata.get("depth_range_mm") is not None:
        chosen, source = metadata["depth_range_mm"], "calibration"
    else:
        source = "option"
    try:
        if chosen is not None and chosen != "auto":
            search = disparity_range(geometry, chosen, None)
            given_near, given_far = (float(v) for v in chosen)
            # the coarse pass still runs: it tells whether the scene lies in the given range
            check = find_search_range(left, right, geometry, metadata, given=search,
                                      min_region_px=min_region_px)
            checked = check.to_dict()
            log.debug("depth range %.1f-%.1f mm from the %s; coarse pass inside fraction %s",
                      given_near, given_far, source, checked.get("coarse_inside_fraction"))
            return search, {"source": source, "depth_range_mm": [given_near, given_far],
                            **checked,
                            "disparity_band_px": [float(v) for v in _band(search)]}
        found = find_search_range(left, right, geometry, metadata,
                                  min_region_px=min_region_px)
    except ValueError as exc:
        raise OcfnError(f"disparity search range: {exc}") from exc
    low, high = _band(found.search)
    far = geometry.fx_px * geometry.baseline_mm / (low + geometry.doffs_px) \
        if low + geometry.doffs_px > 0 else None
    near = geometry.fx_px * geometry.baseline_mm / (high + geometry.doffs_px) \
        if high + geometry.doffs_px > 0 else None
    log.debug("depth range found by the coarse pass: disparities %.2f-%.2f px", low, high)
    info = {"source": "auto", "depth_range_mm": [near, far],
            "disparity_band_px": [float(low), float(high)], **found.to_dict()}
    return found.search, info


def _band(search: DisparityRange) -> tuple[float, float]:
    """The accepted disparities of a search the range code has set (``accept_px``)."""
    return cast(tuple[float, float], search.accept_px)


def bit_depth(left: np.ndarray, calibration: Calibration, option: int | None) -> int | None:
    """The views' bit depth: the option, the calibration's metadata, else the container's."""
    bits = resolve_bit_depth(left, option, declared_bit_depth(calibration.metadata),
                             name="left view")
    return bits or None  # float views: already in [0, 1]


def judge(fused: FusionResult, stereo_depth: np.ndarray, valid_fraction: float,
          edge: tuple[float, int], search: DisparityRange, kind: str,
          inside_fraction: float | None = None) -> tuple[dict, Assessment]:
    """The fit with its quality (residual RMS, R²) and the checks of :mod:`ocfn.trust`."""
    fit = fused.fit.to_dict()
    fit.update(fit_quality(stereo_depth, fused.scaled))
    finite = stereo_depth[np.isfinite(stereo_depth)]
    checked = assess(
        valid_fraction=valid_fraction,
        n_points=int(fit["n"]),
        edge=edge,
        search=search,
        fit=fit,
        kind=kind,
        median_depth_mm=float(np.median(finite)) if finite.size else None,
        inside_fraction=inside_fraction,
    )
    return fit, checked
