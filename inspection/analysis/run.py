"""From a run's journal to ``results.csv`` and ``analysis.json`` (contracts §4).

Works on finished and interrupted runs alike (an incomplete run's verdict is ``INCOMPLETE``),
so an old run folder can be analysed again.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import inspection.analysis.budget as gum
import inspection.analysis.judge as judge
import inspection.analysis.stats as stats
import runformat
from inspection.errors import RunError
from inspection.recipe import CardSpec, Recipe, SweepSpec

RESULT_COLUMNS = ["step", "region", "commanded_um", "stage_position_mm", "depth_mm",
                  "tilt_x_deg", "tilt_y_deg", "rms_um", "ptv_um", "n_px"]


def results_table(manifest: dict[str, Any]):
    """One row per step and region, units in the column names (a pandas DataFrame)."""
    import pandas as pd

    steps = manifest["steps"]
    start = next((s["commanded_mm"] for s in steps if s.get("commanded_mm") is not None), None)
    rows = []
    for entry in steps:
        commanded = entry.get("commanded_mm")
        for region in entry.get("regions", []):
            frames = [d for d in region.get("frame_depths_mm") or [] if d is not None]
            row = {
                "step": entry["index"], "region": region["region"],
                "commanded_um": (commanded - start) * 1000.0 if commanded is not None else None,
                "stage_position_mm": entry.get("measured_mm"),
                **{k: region.get(k) for k in RESULT_COLUMNS[4:]},
                "frames": len(frames),
                "frame_std_um": float(np.std(frames, ddof=1) * 1000.0) if len(frames) > 1
                else None,
                "measure_on": entry.get("measure_on"),
            }
            for key in ("label", "nominal_mm", "truth_depth_mm"):
                if key in region:
                    row[key] = region[key]
            rows.append(row)
    table = pd.DataFrame(rows)
    if table.empty:
        table = pd.DataFrame(columns=RESULT_COLUMNS)
    return table


def analyse(manifest: dict[str, Any], recipe: Recipe,
            calibration: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``analysis.json`` object of a run (see contracts §4).

    ``calibration`` is the run's calibration file (its ``metadata.uncertainty`` feeds the
    budgets; without one the budgets say the calibration's uncertainty is not declared).
    """
    steps = manifest["steps"]
    planned = manifest.get("planned_steps")
    rule = getattr(recipe, "decision_rule", "guarded")
    cal = gum.calibration_uncertainty(calibration)
    out = runformat.new_analysis(manifest["run_id"], recipe.kind,
                                 uncertainty_statement=judge.STATEMENT,
                                 decision_rule={"name": rule, "statement": gum.RULES[rule]},
                                 calibration_uncertainty=cal, steps_completed=len(steps),
                                 steps_planned=planned, planes=[])
    if not cal["declared"]:
        out.setdefault("warnings", []).append(gum.NOT_DECLARED)
    values: dict[str, tuple[float | None, float | None]] = {}
    budgets: dict[str, dict] = {}
    if isinstance(recipe.protocol, SweepSpec) and len(steps) >= 2:
        response = sweep_response(steps, test=recipe.protocol.test)
        actuator = (manifest.get("stage") or {}).get("actuator") or getattr(
            getattr(recipe.rig, "stage", None), "actuator", None)
        judge.judge_sweep(response, steps, cal, actuator)
        out["step_response"] = response
        values = stats.sweep_values(response)
        if response.get("slope_budget"):
            budgets["slope"] = response["slope_budget"]
    elif isinstance(recipe.protocol, CardSpec) and steps:
        rows = [r for r in steps[0].get("regions", []) if "nominal_mm" in r]
        cards = stats.card_table([_card_input(r) for r in rows],
                                 tolerance_pct=recipe.protocol.tolerance_pct)
        judge.judge_cards(cards, rows, cal, rule=rule)
        out["cards"] = cards
        values = stats.card_values(cards)
        found = [c for c in cards if c.get("budget")]
        if found and len(found) == len(cards):
            worst = max(found, key=lambda c: abs(c["error_pct"]))
            budgets["max_error_mm"] = budgets["max_error_pct"] = worst["budget"]
        truth_errors = [abs(c["truth_error_pct"]) for c in cards if "truth_error_pct" in c]
        if truth_errors:
            out["max_truth_error_pct"] = max(truth_errors)
    elif steps and recipe.kind == "single_shot":
        regions = steps[0].get("regions", [])
        ptv = [r["ptv_um"] for r in regions if r.get("ptv_um") is not None]
        values = {"valid_fraction": (steps[0].get("valid_fraction"), None),
                  "max_flatness_um": (max(ptv) if ptv else None, None)}
    elif recipe.kind == "calibration_capture":
        out["calibration_fit"] = manifest.get("calibration_fit")
        values = {"frames_captured": (float(len(steps)), None),
                  "rms_reprojection_px": (manifest.get("calibration_fit", {}).get("rms_px"),
                                          None)}
    if steps and steps[0].get("truth_comparison"):
        out["truth_comparison"] = steps[0]["truth_comparison"]
    if steps:
        for region in steps[0].get("regions", []):
            if region.get("depth_mm") is None:
                if not isinstance(recipe.protocol, CardSpec):  # found, but nothing to fit
                    out["planes"].append(unmeasured_plane(steps[0]["index"], region))
                continue
            out["planes"].append({"step": steps[0]["index"], "region": region["region"],
                                  "bbox_px": region.get("bbox_px"), "mask": region.get("mask"),
                                  "depth_mm": region["depth_mm"], "rms_um": region["rms_um"],
                                  "ptv_um": region["ptv_um"], "tolerance_um": None,
                                  **judge.plane_entry(region, cal)})
            for key in ("truth_depth_mm", "truth_at_centre_mm"):
                if region.get(key) is not None:
                    out["planes"][-1][key] = region[key]
    flatness = [(p["region"], p["ptv_um"], p["noise_ptv_um"]) for p in out["planes"]
                if p["ptv_um"] is not None and (not isinstance(recipe.protocol, CardSpec)
                                                or p["region"].startswith("card-"))]
    criteria, verdict = judge.evaluate(recipe.acceptance, values, rule=rule, budgets=budgets,
                                       flatness=flatness)
    metric = metric_depth_criterion(steps)
    if metric is not None:
        criteria.append(metric)
        verdict = "FAIL"
    out["criteria"] = criteria
    if not criteria:
        out["note"] = "the recipe sets no acceptance criteria: nothing was judged"
    complete = planned is None or len(steps) >= planned
    out["verdict"] = verdict if complete else "INCOMPLETE"
    return out


def unmeasured_plane(step: int, region: dict[str, Any]) -> dict[str, Any]:
    """A region with nothing to fit on the measured map: listed, not measured, no U."""
    found = "found on the fused depth; " if region.get("mask") else ""
    return {"step": step, "region": region["region"], "bbox_px": region.get("bbox_px"),
            "mask": region.get("mask"), "depth_mm": None, "rms_um": None, "ptv_um": None,
            "tolerance_um": None, "budget": None, "measured": False, "noise_um": None,
            "n_eff": None, "noise_ptv_um": None,
            "depth_text": f"not measured ({found}no pixel of the measured depth map in the "
                          f"region to fit)"}


def metric_depth_criterion(steps: list[dict[str, Any]]) -> dict[str, Any] | None:
    """A failed ``metric_depth`` criterion when any step's depth is not metric, else None.

    The pipeline marks a result not metric when the stereo cannot scale the prior (thin
    support, a scene outside the depth range searched, a prior that does not fit); the step's
    journal entry then has ``depth_is_metric: false`` and its warnings give the reason.
    """
    bad = [s for s in steps if s.get("depth_is_metric") is False]
    if not bad:
        return None
    reasons = []
    for step in bad:
        why = [w for w in step.get("warnings", []) if "not metric" in w] or ["not metric"]
        reasons.append(f"step {step.get('index')}: {why[0]}")
    return {"name": "metric_depth", "description": "every step's depth is metric (the stereo "
            "scaled the prior)", "measured": float(len(bad)), "uncertainty": None, "unit": "steps",
            "limit": 0.0, "comparison": "<=", "margin": -float(len(bad)), "status": "FAIL",
            "note": "; ".join(reasons[:3]) + (f"; and {len(reasons) - 3} more"
                                              if len(reasons) > 3 else "")}


def sweep_response(steps: list[dict[str, Any]], *, test: str = "welch") -> dict[str, Any]:
    """The step response of a sweep's journal (regions in the order of the first step)."""
    names = [r["region"] for r in steps[0].get("regions", [])]
    commanded = np.array([s["commanded_mm"] * 1000.0 for s in steps])
    depth = np.full((len(steps), len(names)), np.nan)
    n_frames = max(len(r.get("frame_depths_mm") or [1]) for s in steps for r in s["regions"])
    frames = np.full((len(steps), n_frames), np.nan)
    truth = np.full((len(steps), len(names)), np.nan)
    for k, entry in enumerate(steps):
        by_name = {r["region"]: r for r in entry.get("regions", [])}
        for j, name in enumerate(names):
            region = by_name.get(name, {})
            if region.get("depth_mm") is not None:
                depth[k, j] = region["depth_mm"]
            if region.get("truth_depth_mm") is not None:
                truth[k, j] = region["truth_depth_mm"]
        per_frame = np.array([[np.nan if d is None else d for d in
                               (by_name[n].get("frame_depths_mm") or [np.nan])]
                              + [np.nan] * (n_frames - len(by_name[n].get("frame_depths_mm")
                                                           or [np.nan]))
                              for n in names if n in by_name], dtype=np.float64)
        if per_frame.size:
            frames[k] = np.nanmean(per_frame, axis=0)
    response = stats.step_response(commanded, depth,
                                   frame_depth_mm=frames if n_frames > 1 else None, test=test)
    if np.isfinite(truth).all():
        truth_um = (truth.mean(axis=1) - truth[0].mean()) * 1000.0
        for step, value in zip(response["steps"], truth_um, strict=True):
            step["truth_um"] = float(value)
            if step["measured_um"] is not None:
                step["error_um"] = step["measured_um"] - float(value)
    for step, entry in zip(response["steps"], steps, strict=True):
        step["stage_index"] = entry["index"]
        step["stage_position_mm"] = entry.get("measured_mm")
    return response


def _card_input(region: dict[str, Any]) -> dict[str, Any]:
    frames = [d for d in region.get("frame_depths_mm") or [] if d is not None]
    return {"label": region["label"], "nominal_mm": region["nominal_mm"],
            "measured_mm": region.get("depth_mm"), "sem_mm": region.get("sem_mm"),
            "repeat_mm": float(np.std(frames, ddof=1)) if len(frames) > 1 else 0.0,
            "flatness_um": region.get("ptv_um"), "bbox_px": region.get("bbox_px"),
            "mask": region.get("mask"), "n_px": region.get("n_px"),
            "truth_mm": region.get("truth_depth_mm")}


def write_analysis(store, recipe: Recipe) -> dict[str, Any]:
    """Write ``results.csv`` (+ Parquet) and ``analysis.json`` into the run folder."""
    table = results_table(store.manifest)
    store.write_results(table)
    calibration = None
    path = store.path(runformat.CALIBRATION)
    if path.exists():
        calibration = runformat.read_json(path, error=RunError)
    analysis = analyse(store.manifest, recipe, calibration)
    store.write_json(runformat.ANALYSIS, analysis)
    return analysis


__all__ = ["analyse", "results_table", "sweep_response", "write_analysis"]
