"""The OCFN depth pipeline: raw frame + calibration in, fused depth and its by-products out.

Stages (each timed with ``time.perf_counter``, reported in ``DepthResult.timings_s``):

``rectify``
    split the raw frame into its views (:func:`ocfn.calibration.split_views`) and rectify them
    with maps computed once per calibration (:func:`ocfn.rectify.get_rectifier`);
``setup``
    the monocular prior loaded (cached after the first run) and the disparity search range;
``stereo``
    SGBM disparity with a left-right check over a search range derived from the calibration and
    the working depth range (:mod:`ocfn.stereo`);
``prefilter``
    the pre-filter (grey float32, Gaussian blur, local mean removed) of both views, shared by the
    refinement and the verification when their settings agree;
``refine``
    unbiased sub-pixel refinement (:mod:`ocfn.refine`, when ``options.refine``);
``verify``
    matches that are not distinct from nearby shifts along the epipolar line (noise on a plain
    surface, horizontal edges) dropped (:mod:`ocfn.verify`, unless ``options.verify`` is None);
``clean``
    connected components of the valid disparity smaller than ``min_region_px`` dropped;
``depth``
    ``Z = f·B / (d + doffs)`` (eq. 2), the cleaned stereo depth ``D_abs``;
``mono``
    the monocular relative depth ``D_rel`` (:mod:`ocfn.mono`);
``fit``, ``confidence``, ``smoothing``, ``interpolation``, ``blend``
    the fusion, eq. 3–8 (:mod:`ocfn.fusion`);
``fusion_checks``
    the rest of :func:`ocfn.fusion.fuse` (input validation), so that the stages add up to
    ``total`` up to a few microseconds of bookkeeping.

Nothing here knows where the frame came from: any frame and calibration that follow the
contracts (``docs/architecture.md`` §3, ``docs/contracts.md`` §1) work.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ocfn.calibration import Calibration, split_views
from ocfn.clean import remove_small_regions
from ocfn.depth import depth_from_disparity
from ocfn.errors import FrameError, NoStereoMatchesError, OcfnError
from ocfn.fusion import fuse
from ocfn.image import grey, normalise
from ocfn.mono import load_mono
from ocfn.options import PipelineOptions
from ocfn.planefill import MIN_PLANE_FILL_PX
from ocfn.rectify import StereoGeometry, get_rectifier, rectified_geometry
from ocfn.refine import prefilter_pair, refine_with_mask, second_look
from ocfn.stages import bit_depth, judge, search_range
from ocfn.stereo import compute_disparity_full_width, within_working_range
from ocfn.trust import assess, edge_fraction
from ocfn.veil import remove_veil, veil_from_metadata
from ocfn.verify import distinct_matches

__all__ = ["PipelineOptions", "DepthResult", "run_pipeline", "run_pipeline_rectified"]

SUMMARY_FORMAT = "ocfn-depth-summary/1"

log = logging.getLogger(__name__)


@dataclass
class DepthResult:
    """Everything :func:`run_pipeline` produces (``docs/contracts.md`` §1).

    ``depth`` (H, W) float32 mm: fused; ``stereo_depth`` float32 mm, NaN where none (D_abs);
    ``confidence`` float32 in [0, 1] (w, eq. 7); ``disparity`` float32 px, NaN where unknown;
    ``rectified_left`` the rectified left image; ``fit`` ``{a, b, n, ...}``; ``timings_s`` stage
    -> seconds and ``total``; ``valid_fraction`` of pixels with stereo depth; ``R1`` (3, 3) and
    ``P1`` (3, 4) of the rectified left camera; ``warnings``; ``refined`` (H, W) bool, the
    pixels whose disparity is the sub-pixel refinement's estimate (the others keep SGBM's value:
    :meth:`measured_stereo_depth` leaves them out); ``second_look`` (H, W) bool or None, the
    pixels whose disparity is the refinement's second look without the pre-blur
    (:attr:`ocfn.refine.RefineParams.second_look`: answers, not measurements, so never in
    ``refined``; None when it did not run); ``plane_filled_fraction`` the share of the
    view that :attr:`PipelineOptions.plane_fill` filled with its holes' rim planes.
    """

    depth: np.ndarray
    stereo_depth: np.ndarray
    confidence: np.ndarray
    disparity: np.ndarray
    rectified_left: np.ndarray
    fit: dict
    timings_s: dict[str, float]
    valid_fraction: float
    R1: np.ndarray
    P1: np.ndarray
    warnings: list[str] = field(default_factory=list)
    options: PipelineOptions = field(default_factory=PipelineOptions)
    geometry: StereoGeometry | None = None
    search: tuple[int, int] | None = None
    depth_is_metric: bool = True
    depth_range: dict | None = None
    checks: dict = field(default_factory=dict)
    refined: np.ndarray | None = None
    second_look: np.ndarray | None = None
    plane_filled_fraction: float = 0.0
    veil: dict | None = None

    def blind_columns(self) -> int:
        """How many columns on the left have no possible stereo match, px.

        A left-view pixel in column ``x`` matches at ``x - d``: left of the searched
        ``min_disparity`` (and of SGBM's first block) the right view holds no candidate at any
        searched disparity, so the fused depth there is the prior's extrapolation alone.
        """
        block = self.options.stereo.block_size
        return max(block, self.search[0]) if self.search else block

    def measured_stereo_depth(self) -> np.ndarray:
        """``stereo_depth`` on the refined pixels alone (NaN elsewhere), float32 mm.

        The pixels the sub-pixel refinement did not refine keep SGBM's value in ``disparity``
        and ``stereo_depth`` (:attr:`ocfn.refine.RefineParams.on_reject`), which is biased
        toward whole pixels; measurements use this map. Without the refinement, or when the
        result does not say, the whole ``stereo_depth``.
        """
        if self.refined is None or not self.options.refine:
            return self.stereo_depth
        return np.where(self.refined, self.stereo_depth, np.float32(np.nan)).astype(np.float32)

    def summary(self) -> dict:
        """What ``summary.json`` holds: timings, the scale fit, coverage, ``R1`` and ``P1``."""
        height, width = self.depth.shape
        finite = self.depth[np.isfinite(self.depth)]
        stats = (
            {
                "min": float(finite.min()),
                "median": float(np.median(finite)),
                "max": float(finite.max()),
            }
            if finite.size
            else None
        )
        geometry = self.geometry
        return {
            "format": SUMMARY_FORMAT,
            "size_px": [width, height],
            "mono": self.options.mono,
            "fusion": self.options.fusion,
            "refine": self.options.refine,
            "min_region_px": self.options.min_region_px,
            "depth_range_mm": _range_used_mm(self),
            "depth_range": dict(self.depth_range) if self.depth_range else None,
            "disparity_search_px": list(self.search) if self.search else None,
            "fit": dict(self.fit),
            "valid_fraction": self.valid_fraction,
            "refined_fraction": (float(self.refined.mean()) if self.refined is not None
                                 else None),
            "second_look_fraction": (float(self.second_look.mean())
                                     if self.second_look is not None else None),
            "plane_fill": self.options.plane_fill,
            "plane_filled_fraction": self.plane_filled_fraction,
            "blind_columns_px": self.blind_columns(),
            "veil": dict(self.veil) if self.veil else None,
            "depth_is_metric": self.depth_is_metric,
            "checks": dict(self.checks),
            "depth_mm": stats,
            "timings_s": dict(self.timings_s),
            "R1": np.asarray(self.R1, dtype=float).tolist(),
            "P1": np.asarray(self.P1, dtype=float).tolist(),
            "fx_px": geometry.fx_px if geometry else None,
            "baseline_mm": geometry.baseline_mm if geometry else None,
            "doffs_px": geometry.doffs_px if geometry else None,
            "warnings": list(self.warnings),
        }


def _grey(image: np.ndarray, name: str) -> np.ndarray:
    """One channel, 8/16-bit kept; float accepted when finite (:func:`ocfn.image.grey`)."""
    return grey(image, name=name)


def _range_used_mm(result: DepthResult) -> list | None:
    """The working depth range of a result, mm (``None`` for an infinite far end)."""
    if result.depth_range and "depth_range_mm" in result.depth_range:
        return list(result.depth_range["depth_range_mm"])
    rng = result.options.depth_range_mm
    return list(rng) if isinstance(rng, tuple) else None


def run_pipeline(
    frame: np.ndarray, calibration: Calibration, options: PipelineOptions | None = None
) -> DepthResult:
    """Depth from one raw sensor frame that holds both views (ARCHITECTURE §3–4).

    Parameters
    ----------
    frame : ndarray, shape (H, W) or (H, W, 3)
        The raw frame; ``(W, H)`` must equal ``calibration.raw_size``. uint8, uint16 (12-bit
        data) or finite float; colour is converted to grey.
    calibration : Calibration
    options : PipelineOptions, optional

    Returns
    -------
    DepthResult

    Raises
    ------
    FrameError
        Size mismatch, unsupported dtype, NaN/inf values.
    NoStereoMatchesError
        No stereo match and a prior that needs stereo (``guided``, ``none``).
    ModelError
        A missing or malformed model, or one that returns the wrong shape.
    """
    options = options or PipelineOptions()
    if not isinstance(calibration, Calibration):
        raise TypeError(f"calibration must be a Calibration, got {type(calibration).__name__}")
    start = time.perf_counter()
    grey = _grey(frame, "raw frame")
    timings: dict[str, float] = {}
    t = time.perf_counter()
    grey, veil_info = _without_veil(grey, calibration, options)
    if veil_info.get("removed"):
        timings["veil"] = time.perf_counter() - t
    t = time.perf_counter()
    left_raw, right_raw = split_views(grey, calibration)
    rectifier = get_rectifier(calibration)
    left, right = rectifier.rectify(left_raw, right_raw)
    timings["rectify"] = time.perf_counter() - t
    result = _run(
        left,
        right,
        rectifier.geometry,
        np.asarray(rectifier.R1),
        calibration,
        options,
        start,
        timings,
    )
    result.veil = veil_info
    return result


def _without_veil(grey: np.ndarray, calibration: Calibration, options: PipelineOptions
                  ) -> tuple[np.ndarray, dict]:
    """The raw frame less its veil of unfocused light (:mod:`ocfn.veil`) when the calibration
    describes one and :attr:`PipelineOptions.veil` is on, and what was done."""
    veil = veil_from_metadata(calibration.metadata)
    if veil is None:
        return grey, {"removed": False, "reason": "the calibration has no metadata.veil"}
    if not options.veil:
        return grey, {"removed": False, "reason": "turned off (veil = false)", **veil.to_dict()}
    rois = (calibration.left.roi, calibration.right.roi)
    cleaned = remove_veil(grey, rois, veil)
    return cleaned, {"removed": True, **veil.to_dict()}


def run_pipeline_rectified(
    left: np.ndarray,
    right: np.ndarray,
    calibration: Calibration,
    options: PipelineOptions | None = None,
) -> DepthResult:
    """Depth from an already rectified pair (``ocfn depth --left/--right``).

    No rectification is applied; the disparity is ``x_left - x_right`` (Middlebury) and depth is
    ``fx·B / (d + c_x,right - c_x,left)``. The views must match ``calibration``'s view size.
    """
    options = options or PipelineOptions()
    if not isinstance(calibration, Calibration):
        raise TypeError(f"calibration must be a Calibration, got {type(calibration).__name__}")
    start = time.perf_counter()
    left = _grey(left, "left view")
    right = _grey(right, "right view")
    geometry = rectified_geometry(calibration)
    for name, view in (("left", left), ("right", right)):
        if (view.shape[1], view.shape[0]) != tuple(geometry.size):
            raise FrameError(
                f"{name} view is {view.shape[1]}x{view.shape[0]} px but the calibration's view "
                f"size is {geometry.size[0]}x{geometry.size[1]} px"
            )
    result = _run(left, right, geometry, np.eye(3), calibration, options, start,
                  {"rectify": 0.0})
    result.veil = {"removed": False, "reason": "a rectified pair is used as given"}
    return result


def _run(
    left: np.ndarray,
    right: np.ndarray,
    geometry: StereoGeometry,
    R1: np.ndarray,
    calibration: Calibration,
    options: PipelineOptions,
    start: float,
    timings: dict[str, float],
) -> DepthResult:
    def lap(name: str, t0: float) -> float:
        now = time.perf_counter()
        timings[name] = now - t0
        return now

    t = time.perf_counter()
    prior = load_mono(options.mono)  # a bad model fails before the stereo work
    warnings: list[str] = []
    bits = bit_depth(left, calibration, options.bit_depth)
    view = normalise(left, bits, name="left view")  # what the prior sees, in [0, 1]
    t = lap("setup", t)
    search, range_info = search_range(left, right, geometry, calibration,
                                      options.depth_range_mm, options.min_region_px)
    t = lap("depth_range", t)
    disparity = compute_disparity_full_width(left, right, search, options.stereo)
    edge = edge_fraction(disparity, search)
    t = lap("stereo", t)
    refinement, verify = options.refinement, options.verify
    # the refinement and the verification pre-filter the views alike: filter once when they can
    views: tuple[np.ndarray, np.ndarray] | None = None
    if (options.refine and verify is not None
            and (refinement.sigma, refinement.highpass, refinement.normalise)
            == (verify.sigma, verify.highpass, verify.normalise)):
        views = prefilter_pair(left, right, sigma=verify.sigma, highpass=verify.highpass,
                               normalise=verify.normalise)
    t = lap("prefilter", t)
    log.debug("views pre-filtered once for the refinement and the verification: %s",
              views is not None)
    refined = np.zeros(disparity.shape, bool)
    looked = None
    if options.refine:
        start_disparity = disparity
        disparity, refined = (refine_with_mask(*views, disparity, refinement, prefiltered=True,
                                               raw_right=right)
                              if views is not None
                              else refine_with_mask(left, right, disparity, refinement))
    t = lap("refine", t)
    if options.refine and refinement.second_look:  # the unrefined pixels, without the pre-blur
        disparity, looked = second_look(left, right, start_disparity, disparity, refined,
                                        refinement)
        t = lap("second_look", t)
    if verify is not None:
        disparity = (distinct_matches(*views, disparity, verify, prefiltered=True)
                     if views is not None
                     else distinct_matches(left, right, disparity, verify))
    disparity = within_working_range(disparity, search)
    t = lap("verify", t)
    disparity = remove_small_regions(disparity, min_region_px=options.min_region_px)
    t = lap("clean", t)
    stereo_depth = depth_from_disparity(disparity, geometry)
    valid = np.isfinite(stereo_depth)
    disparity[~valid] = np.nan  # d + doffs <= 0 has no depth either
    refined &= valid
    if looked is not None:
        looked &= valid
    if options.refine and refined.sum() < valid.sum():  # some answers kept a start value
        # the refined pixels are cleaned as a map of their own: an island of them joined to
        # the rest only through kept start values is what the cleaning drops without them
        refined &= np.isfinite(remove_small_regions(np.where(refined, disparity, np.nan),
                                                    min_region_px=options.min_region_px))
    valid_fraction = float(valid.mean())
    t = lap("depth", t)
    common: dict[str, Any] = dict(
        disparity=disparity,
        refined=refined,
        second_look=looked,
        rectified_left=left,
        valid_fraction=valid_fraction,
        R1=R1,
        P1=np.asarray(geometry.P1),
        options=options,
        geometry=geometry,
        search=(search.min_disparity, search.num_disparities),
        depth_range=range_info,
    )
    if not valid.any():
        if prior.needs_stereo:
            raise NoStereoMatchesError(
                f"stereo matching found no valid disparity on the {left.shape[1]}x"
                f"{left.shape[0]} px views (search {search.min_disparity}.."
                f"{search.min_disparity + search.num_disparities} px): no texture, a wrong "
                f"depth range, or views that do not overlap; mono '{options.mono}' needs stereo"
            )
        relative = prior.predict(view)
        lap("mono", t)
        warnings.append(
            "no stereo match: depth is the monocular prior's relative "
            f"{prior.kind.replace('_', ' ')} (unitless), not mm"
        )
        checked = assess(valid_fraction=0.0, n_points=0, edge=edge, search=search,
                         inside_fraction=range_info.get("coarse_inside_fraction"))
        warnings.extend(checked.warnings)
        common["checks"] = checked.checks
        timings["total"] = time.perf_counter() - start
        log.debug("no stereo match: the depth is mono %r's relative %s", options.mono, prior.kind)
        _log_timings(timings)
        return DepthResult(
            depth=relative.astype(np.float32, copy=False),
            stereo_depth=stereo_depth,
            confidence=np.ones_like(stereo_depth),
            fit={"a": 1.0, "b": 0.0, "n": 0, "space": "none", "robust": False},
            timings_s=timings,
            warnings=warnings,
            depth_is_metric=False,
            **common,
        )
    relative = prior.predict(view, stereo_depth=stereo_depth)
    if relative.shape != stereo_depth.shape:
        raise OcfnError(
            f"mono '{options.mono}' returned {relative.shape}, expected {stereo_depth.shape}"
        )
    t = lap("mono", t)
    fused = fuse(relative, stereo_depth, mode=options.fusion, kind=prior.kind,
                 plane_fill=options.plane_fill,
                 plane_fill_min_px=max(options.min_region_px, MIN_PLANE_FILL_PX),
                 plane_fill_inner_px=refinement.reach_px if options.refine else 0)
    fuse_s = time.perf_counter() - t
    timings.update(fused.timings_s)
    timings["fusion_checks"] = max(0.0, fuse_s - sum(fused.timings_s.values()))
    warnings.extend(fused.warnings)
    inside = range_info.get("coarse_inside_fraction")
    fit, checked = judge(fused, stereo_depth, valid_fraction, edge, search, prior.kind, inside)
    warnings.extend(checked.warnings)
    timings["total"] = time.perf_counter() - start
    _log_timings(timings)
    return DepthResult(
        depth=fused.depth,
        stereo_depth=stereo_depth,
        confidence=fused.weight,
        fit=fit,
        timings_s=timings,
        warnings=warnings,
        depth_is_metric=checked.metric,
        checks=checked.checks,
        plane_filled_fraction=fused.plane_filled_fraction,
        **common,
    )


def _log_timings(timings: dict[str, float]) -> None:
    """The stage timings at debug level, slowest first."""
    if log.isEnabledFor(logging.DEBUG):
        stages = sorted((item for item in timings.items() if item[0] != "total"),
                        key=lambda item: -item[1])
        log.debug("depth in %.3f s: %s", timings["total"],
                  ", ".join(f"{name} {seconds:.3f} s" for name, seconds in stages))
