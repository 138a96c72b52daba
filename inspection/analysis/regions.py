"""Regions of a step: the target grid of a sweep, the cards, a shot's planes; and their fits.

A region is a small dict: ``name``, ``box`` (x, y, w, h) px in the rectified left view or
``mask`` (H, W) bool, and for cards ``label`` and ``nominal_mm``. :func:`fit_regions` fits a
plane to each region (``ocfn.measure.fit_plane``) on every frame's depth map and averages the
frames, giving one row per region for ``results.csv``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from inspection.analysis.budget import region_noise
from inspection.analysis.edges import trim_occluding_edges
from inspection.analysis.fitting import find_layers, find_planes
from inspection.analysis.sensitivity import (
    EDGE_ERODE_PX,
    edge_sensitivity,
    measured_only,
    on_centre_ray,
    safe_fit,
    stereo_reference,
    trim_sensitivity,
    used_pixels,
)
from inspection.errors import RunError
from inspection.recipe import CardSpec, GridSpec, ShotSpec

#: pixels whose depth errors move together (the fusion's 9 x 9 Gaussian, eq. 7): the standard
#: error of a plane's depth counts n_px / CORRELATED_PX independent samples, not n_px
CORRELATED_PX = 81


def target_box(depth: np.ndarray, grid: GridSpec, *, P1: np.ndarray) -> tuple[tuple, str]:
    """The box the sweep's region grid covers: the recipe's, or the largest plane's.

    The automatic box is the bounding box of the largest plane ``segment_planes`` finds on the
    first step's depth, shrunk by ``grid.margin`` on each side.
    """
    if grid.box_px is not None:
        return tuple(grid.box_px), "recipe"
    from ocfn.measure import segment_planes

    planes = segment_planes(depth, P1=P1)
    if not planes:
        raise RunError("sweep.regions.box_px = \"auto\": no plane found on the first step's "
                       "depth; give the target's box in the recipe")
    x, y, w, h = (int(v) for v in _get(planes[0], "bbox"))
    mx, my = int(round(w * grid.margin)), int(round(h * grid.margin))
    return (x + mx, y + my, max(w - 2 * mx, 1), max(h - 2 * my, 1)), "auto: largest plane"


def grid_regions(box: tuple | list, grid: GridSpec) -> list[dict[str, Any]]:
    """``rows x cols`` cells of ``box`` named ``r<row>c<col>``."""
    from ocfn.measure import region_grid

    cells = region_grid(tuple(int(v) for v in box), grid.rows, grid.cols)
    return [{"name": f"r{i // grid.cols}c{i % grid.cols}", "box": tuple(int(v) for v in cell)}
            for i, cell in enumerate(cells)]


def shot_regions(depth: np.ndarray, protocol: CardSpec | ShotSpec, *, P1: np.ndarray,
                 truth: Any = None, blind_px: int = 0) -> list[dict[str, Any]]:
    """The regions of a card or single-shot step: the recipe's boxes or the planes found.

    Card planes are found as depth layers (:func:`~inspection.analysis.fitting.find_layers`,
    ``segment = "layers"``) or by :func:`~inspection.analysis.fitting.find_planes`
    (``"planes"``, also used for single shots). For cards, each plane
    goes to the nominal depth nearest to it when that is within ``match_window_mm`` (less than
    half the spacing of the cards); the fragments of a card (an occluded card shows an L-shaped
    strip, often split in two) are united. With ``edge_margin_px`` > 0 each fragment first
    loses its pixels near an edge onto a farther surface
    (:func:`~inspection.analysis.edges.trim_occluding_edges`); a card that the margin would
    empty is measured untrimmed. A card with no plane gets a region without a mask
    (reported as not found). ``truth`` is never used to find or match anything.

    Nothing is found in the ``blind_px`` columns on the left where stereo has no possible
    match (:meth:`ocfn.pipeline.DepthResult.blind_columns`): the fused depth there is the
    prior's extrapolation, not a view of the scene's depth, and a plane found in it would be
    one the camera cannot measure.
    """
    if blind_px > 0:
        depth = np.array(depth, dtype=np.float32, copy=True)
        depth[:, :blind_px] = np.nan
    if isinstance(protocol, CardSpec):
        nominal = dict(protocol.nominal_mm)
        if protocol.regions:
            return [{"name": f"card-{r.name}", "box": r.box_px, "label": r.name,
                     "nominal_mm": nominal[r.name]} for r in protocol.regions]
        if protocol.segment == "layers":
            planes = find_layers(depth, min_area_px=protocol.min_area_px)
        else:
            planes = find_planes(depth, P1=P1, factor=protocol.segment_factor,
                                 tolerance_mm=protocol.segment_tolerance_mm,
                                 min_area_px=protocol.min_area_px)
        labels = [label for label, _ in protocol.nominal_mm]
        depths = np.array([nominal[label] for label in labels])
        masks: dict[str, np.ndarray] = {}
        whole: dict[str, np.ndarray] = {}
        margin = float(getattr(protocol, "edge_margin_px", 0.0))
        for plane in planes:
            k = int(np.argmin(np.abs(depths - plane["depth_mm"])))
            if abs(depths[k] - plane["depth_mm"]) <= protocol.match_window_mm:
                label = labels[k]
                whole[label] = whole[label] | plane["mask"] if label in whole else plane["mask"]
                mask = plane["mask"]
                if margin > 0:  # the outline and the fattened strip beyond it (edges.py)
                    mask = trim_occluding_edges(mask, depth, layer_mm=plane["depth_mm"],
                                                margin_px=margin)
                masks[label] = masks[label] | mask if label in masks else mask
        for label, mask in masks.items():
            if not mask.any():  # narrower than the margin everywhere: measure it untrimmed
                masks[label] = whole[label]
        out = []
        for label in labels:
            region = {"name": f"card-{label}", "label": label, "nominal_mm": nominal[label]}
            if label in masks:
                region["mask"] = masks[label]
                region["save_mask"] = True
            out.append(region)
        return out
    if protocol.regions:
        return [{"name": r.name, "box": r.box_px} for r in protocol.regions]
    planes = find_planes(depth, P1=P1)
    return [{"name": f"plane-{i}", "mask": p["mask"], "save_mask": True}
            for i, p in enumerate(planes)]


def fit_regions(maps: list[np.ndarray], regions: list[dict[str, Any]], *, P1: np.ndarray,
                robust: bool = True, trim_sigma: float = 0.0,
                truth_depth: np.ndarray | None = None,
                truth_labels: np.ndarray | None = None,
                truth_names: dict[int, str] | None = None,
                reference_maps: list[np.ndarray] | None = None) -> list[dict[str, Any]]:
    """Fit a plane to each region on each frame's depth map; one row per region.

    Parameters
    ----------
    maps : list of ndarray, shape (H, W), float32, mm
        One depth map per frame of the step.
    regions : list of dict
        From :func:`grid_regions` or :func:`shot_regions`.
    P1 : ndarray, shape (3, 4)
        The rectified left camera's projection (back-projects pixels for the plane fit).
    robust : bool
        Robust plane fits (outliers down-weighted).
    trim_sigma : float
        Trim the fit to the pixels within ``trim_sigma`` robust sigmas of the plane
        (:func:`~inspection.analysis.fitting.trimmed_plane_fit`); 0: no trimming.
    truth_depth, truth_labels : ndarray, shape (H, W), optional
        The virtual rig's ground truth: each region's true plane depth is fitted the same way,
        restricted to the object named by the region's ``label`` (``truth_names`` maps label
        ids to names) or else to the region's majority object.
    reference_maps : list of ndarray, optional
        The stereo depth of each frame when ``maps`` are fused depths: each region's plane is
        fitted to it too and evaluated on the fused plane's centre ray (``stereo_depth_mm``),
        with the share of the region's pixels it has (``stereo_share``) — the budget's
        method component (fusion against the stereo it rests on). The fused fits' ``rms_um``,
        ``ptv_um``, ``n_px``, ``sem_mm`` and noise are then over the measured pixels only
        (:func:`~inspection.analysis.sensitivity.measured_only`): the filled ones shape the
        plane but are not measurements.

    Returns
    -------
    list of dict
        ``region``, ``bbox_px``, ``depth_mm`` (mean over frames), ``frame_depths_mm``,
        ``tilt_x_deg``, ``tilt_y_deg``, ``rms_um``, ``ptv_um``, ``n_px``, ``sem_mm``, the noise
        of :func:`noise_summary` and, where
        known, ``truth_depth_mm``, ``label``, ``nominal_mm``, ``mask_array``.
    """
    from ocfn.measure import region_mask

    # on a fused map, each frame's measured pixels: those with a stereo depth
    measured = None if reference_maps is None else [np.isfinite(r) for r in reference_maps]
    rows = []
    for region in regions:
        where = region.get("mask") if region.get("mask") is not None else region.get("box")
        row: dict[str, Any] = {"region": region["name"]}
        for key in ("label", "nominal_mm"):
            if key in region:
                row[key] = region[key]
        if where is None:
            row.update(_empty_fit())
            rows.append(row)
            continue
        if isinstance(where, np.ndarray):
            row["bbox_px"] = _bbox(where)
            if region.get("save_mask"):
                row["mask_array"] = where
        else:
            row["bbox_px"] = [int(v) for v in where]
        if measured is None:
            fits = [safe_fit(depth, where, P1, robust, trim_sigma) for depth in maps]
        else:  # a fused map: the trim and the statistics from its measured pixels
            fits = [safe_fit(depth, where, P1, robust, trim_sigma, m)
                    for depth, m in zip(maps, measured, strict=True)]
            fits = [None if f is None else measured_only(f, m, where, P1)
                    for f, m in zip(fits, measured, strict=True)]
        good = [f for f in fits if f is not None]
        if not good:
            row.update(_empty_fit())
        else:
            depths = [float(f.center_depth_mm) for f in good]
            row.update({
                "depth_mm": float(np.mean(depths)),
                "frame_depths_mm": [float(f.center_depth_mm) if f is not None else None
                                    for f in fits],
                "tilt_x_deg": float(np.mean([f.tilt_x_deg for f in good])),
                "tilt_y_deg": float(np.mean([f.tilt_y_deg for f in good])),
                "rms_um": _mean_or_none([f.rms_um for f in good]),
                "ptv_um": _mean_or_none([f.ptv_um for f in good]),
                "n_px": int(np.mean([f.n_px for f in good])),
                "sem_mm": _sem_mm(good),
                **noise_summary(good),
            })
        if good and trim_sigma > 0:
            row["trim_sensitivity_um"] = trim_sensitivity(maps, fits, where, P1, robust,
                                                           trim_sigma, measured)
        if good and isinstance(where, np.ndarray):
            row.update(edge_sensitivity(maps, fits, where, P1, robust, trim_sigma))
        if reference_maps is not None and good:
            row.update(stereo_reference(reference_maps, where, P1, robust, trim_sigma, good[0]))
        if truth_depth is not None:
            truth_where = where
            named = [i for i, n in (truth_names or {}).items() if n == region.get("label")]
            if truth_labels is not None and named:  # the object the region is meant to be
                truth_where = region_mask(truth_labels.shape, where) & np.isin(truth_labels,
                                                                               named)
            elif truth_labels is not None and isinstance(where, np.ndarray):
                truth_where = _majority(where, truth_labels)
            fit = safe_fit(np.asarray(truth_depth, dtype=np.float32), truth_where, P1, False, 0.0)
            row["truth_depth_mm"] = float(fit.center_depth_mm) if fit is not None else None
            if good and not named:  # a found plane: the true surface on the pixels it used
                fit = safe_fit(np.asarray(truth_depth, dtype=np.float32),
                           used_pixels(good[0], where, truth_depth.shape), P1, False, 0.0)
            if fit is not None and good:  # the true plane on the measured plane's centre ray
                row["truth_at_centre_mm"] = on_centre_ray(fit, good[0], where, P1)
        rows.append(row)
    return rows


def noise_summary(fits: list[Any]) -> dict[str, Any]:
    """The residuals' noise of a region, averaged over its frames' fits (budget inputs).

    ``noise_um`` (per-pixel σ), ``n_eff`` (independent samples), ``corr_area_px``,
    ``corr_length_px``, ``misfit_um`` and ``misfit_sd_um`` of
    :func:`inspection.analysis.budget.region_noise`.
    """
    stats = [s for s in (region_noise(f.residual_um) for f in fits) if s is not None]
    if not stats:
        return {"noise_um": None, "n_eff": None, "corr_area_px": None, "misfit_um": None}
    return {**_fixed_pattern(fits, stats),
            "noise_um": float(np.sqrt(np.mean([s["noise_um"] ** 2 for s in stats]))),
            "n_eff": float(np.mean([s["n_eff"] for s in stats])),
            "corr_area_px": float(np.mean([s["corr_area_px"] for s in stats])),
            "corr_length_px": float(np.mean([s["corr_length_px"] for s in stats])),
            "misfit_um": float(np.mean([s["misfit_um"] for s in stats])),
            "misfit_sd_um": float(np.sqrt(np.mean([s["misfit_sd_um"] ** 2 for s in stats])))}


def _fixed_pattern(fits: list[Any], stats: list[dict[str, Any]]) -> dict[str, Any]:
    """The part of the noise of a region's mean that is the same on every frame, µm.

    One frame's residuals give ``u₁ = σ/√n_eff``, the uncertainty of the region's mean from
    its spatial noise, of which a part ``u_p`` is the same on every frame (the texture's
    pattern) and a part ``u_v`` is new on each. The mean residual map over the F frames gives
    ``u_m² = u_p² + u_v²/F`` and one frame ``u₁² = u_p² + u_v²``, so
    ``u_p² = (F·u_m² − u₁²)/(F − 1)``. The whole-region offset that moves from frame to frame
    is not in any residual map (each frame's plane takes it out): the repeatability across
    frames holds it, and ``u_v`` with it. Empty with one frame.
    """
    shapes = {f.residual_um.shape for f in fits}
    if len(fits) < 2 or len(shapes) != 1 or len(stats) != len(fits):
        return {}
    stack = np.stack([f.residual_um for f in fits])
    mean = np.where(np.isfinite(stack).all(axis=0), stack.mean(axis=0), np.nan)
    pooled = region_noise(mean)
    if pooled is None:
        return {}
    F = len(fits)
    u1 = float(np.mean([s["noise_um"] ** 2 / s["n_eff"] for s in stats]))
    um = pooled["noise_um"] ** 2 / pooled["n_eff"]
    return {"u_pattern_um": float(np.sqrt(max((F * um - u1) / (F - 1), 0.0))),
            "u_single_um": float(np.sqrt(u1))}


def _mean_or_none(values: list[float]) -> float | None:
    """The mean of the finite values; None when there is none."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else None


def _sem_mm(fits: list[Any]) -> float | None:
    """A region's standard error from its residual RMS over n_px / CORRELATED_PX samples."""
    rms_um = _mean_or_none([f.rms_um for f in fits])
    if rms_um is None:
        return None
    return rms_um / 1000.0 / float(np.sqrt(max(np.mean([f.n_px for f in fits]) / CORRELATED_PX,
                                                1.0)))


def _empty_fit() -> dict[str, Any]:
    return {"depth_mm": None, "frame_depths_mm": [], "tilt_x_deg": None, "tilt_y_deg": None,
            "rms_um": None, "ptv_um": None, "n_px": 0, "sem_mm": None}


def _majority(mask: np.ndarray, labels: np.ndarray) -> np.ndarray:
    values = labels[mask]
    values = values[values > 0] if np.any(values > 0) else values
    if values.size == 0:
        return mask
    label = np.bincount(values.astype(np.int64).ravel()).argmax()
    return mask & (labels == label)


def _bbox(mask: np.ndarray) -> list[int]:
    from ocfn.measure import mask_bbox

    return list(mask_bbox(mask))


def _get(obj: Any, name: str) -> Any:
    return obj[name] if isinstance(obj, dict) else getattr(obj, name)


__all__ = ["EDGE_ERODE_PX", "fit_regions", "grid_regions", "shot_regions", "target_box",
           "used_pixels"]
