"""Regions of a step: the target grid of a sweep, the cards, a shot's planes; and their fits.

A region is a small dict: ``name``, ``box`` (x, y, w, h) px in the rectified left view or
``mask`` (H, W) bool, and for cards ``label`` and ``nominal_mm``. :func:`fit_regions` fits a
plane to each region (``ocfn.measure.fit_plane``) on every frame's depth map and averages the
frames, giving one row per region for ``results.csv``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from inspection.analysis.stats import match_planes
from inspection.errors import RunError
from inspection.recipe import CardSpec, GridSpec, ShotSpec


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
                 truth: Any = None) -> list[dict[str, Any]]:
    """The regions of a card or single-shot step: the recipe's boxes or the planes found.

    For cards, found planes are matched one to one to the nominal depths (least total
    difference, within 5 %); a card with no plane gets a region without a box (no fit).
    """
    if isinstance(protocol, CardSpec):
        nominal = dict(protocol.nominal_mm)
        if protocol.regions:
            return [{"name": f"card-{r.name}", "box": r.box_px, "label": r.name,
                     "nominal_mm": nominal[r.name]} for r in protocol.regions]
        planes = _segment(depth, P1, protocol.min_area_px)
        found = [float(_get(_get(p, "fit"), "center_depth_mm")) for p in planes]
        labels = [label for label, _ in protocol.nominal_mm]
        match = match_planes([nominal[label] for label in labels], found)
        out = []
        for label, index in zip(labels, match, strict=True):
            region = {"name": f"card-{label}", "label": label, "nominal_mm": nominal[label]}
            if index is not None:
                region["mask"] = np.asarray(_get(planes[index], "mask"), dtype=bool)
                region["save_mask"] = True
            out.append(region)
        return out
    if protocol.regions:
        return [{"name": r.name, "box": r.box_px} for r in protocol.regions]
    planes = _segment(depth, P1, 2000)
    return [{"name": f"plane-{i}", "mask": np.asarray(_get(p, "mask"), dtype=bool),
             "save_mask": True} for i, p in enumerate(planes)]


def _segment(depth: np.ndarray, P1: np.ndarray, min_area_px: int) -> list[Any]:
    from ocfn.measure import segment_planes

    planes = segment_planes(depth, P1=P1, min_px=max(int(min_area_px), 3))
    return [p for p in planes if int(np.count_nonzero(_get(p, "mask"))) >= min_area_px]


def fit_regions(maps: list[np.ndarray], regions: list[dict[str, Any]], *, P1: np.ndarray,
                robust: bool = True, truth_depth: np.ndarray | None = None,
                truth_labels: np.ndarray | None = None) -> list[dict[str, Any]]:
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
    truth_depth, truth_labels : ndarray, shape (H, W), optional
        The virtual rig's ground truth: each region's true plane depth is fitted the same way
        (restricted to the region's majority object when labels are given).

    Returns
    -------
    list of dict
        ``region``, ``bbox_px``, ``depth_mm`` (mean over frames), ``frame_depths_mm``,
        ``tilt_x_deg``, ``tilt_y_deg``, ``rms_um``, ``ptv_um``, ``n_px``, ``sem_mm`` and, where
        known, ``truth_depth_mm``, ``label``, ``nominal_mm``, ``mask_array``.
    """
    from ocfn.measure import fit_plane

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
        fits = [_fit(fit_plane, depth, where, P1, robust) for depth in maps]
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
                "rms_um": float(np.mean([f.rms_um for f in good])),
                "ptv_um": float(np.mean([f.ptv_um for f in good])),
                "n_px": int(np.mean([f.n_px for f in good])),
                "sem_mm": float(np.mean([f.rms_um for f in good]) / 1000.0
                                / np.sqrt(max(np.mean([f.n_px for f in good]), 1.0))),
            })
        if truth_depth is not None:
            truth_where = where
            if truth_labels is not None and isinstance(where, np.ndarray):
                truth_where = _majority(where, truth_labels)
            fit = _fit(fit_plane, np.asarray(truth_depth, dtype=np.float32), truth_where, P1,
                       False)
            row["truth_depth_mm"] = float(fit.center_depth_mm) if fit is not None else None
        rows.append(row)
    return rows


def _fit(fit_plane, depth, where, P1, robust):
    from ocfn.errors import OcfnError

    try:
        return fit_plane(depth, where, P1=P1, robust=robust)
    except (OcfnError, ValueError):
        return None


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
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return [0, 0, 0, 0]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1),
            int(ys.max() - ys.min() + 1)]


def _get(obj: Any, name: str) -> Any:
    return obj[name] if isinstance(obj, dict) else getattr(obj, name)


__all__ = ["fit_regions", "grid_regions", "shot_regions", "target_box"]
