"""Analysis on arrays: the step response (resolution test), the card table (accuracy test),
expanded uncertainties (k = 2) and the verdict of each acceptance criterion.

These functions take plain arrays and numbers, so they are tested with synthetic per-region
depths; :mod:`inspection.runner` feeds them the plane fits of a run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

from inspection.recipe import Criterion
from runformat import finite_or_none

K_COVERAGE = 2.0
ALPHA = 0.01
TESTS = {
    "welch": "one-sided Welch t-test on the per-region displacements, p < 0.01",
    "paired": "one-sided paired t-test on each region's change between the two steps, p < 0.01",
}
UNCERTAINTY_STATEMENT = (
    "Expanded uncertainties (k = 2) combine the spread across regions (standard error of the "
    "mean over the regions) with the frame-to-frame repeatability at each step; the slope's "
    "uncertainty is twice the standard error of the least-squares fit. They do not include the "
    "calibration's own uncertainty (baseline, focal length), which scales every depth alike."
)


def step_response(commanded_um: np.ndarray, region_depth_mm: np.ndarray, *,
                  frame_depth_mm: np.ndarray | None = None, alpha: float = ALPHA,
                  max_lag: int = 3, test: str = "welch") -> dict[str, Any]:
    """The paper's resolution test from per-region plane depths at each stage position.

    Parameters
    ----------
    commanded_um : ndarray, shape (N,)
        Commanded stage displacement of each step, µm (any origin).
    region_depth_mm : ndarray, shape (N, R)
        Plane depth at the centre of each of the R regions at each step, mm (NaN: no fit).
    frame_depth_mm : ndarray, shape (N, F), optional
        Mean depth over the regions for each of F frames per step, mm; gives the repeatability.
    alpha : float
        Significance level of the step test.
    max_lag : int
        Also test steps of 2 .. ``max_lag`` positions (what is resolved at 2x, 3x the step).
    test : {"welch", "paired"}
        Which test decides ``resolved``: Welch's t-test between the two steps' samples of
        region displacements, or the paired t-test on each region's own change (the regions
        are the same at both steps, so their fixed differences cancel). Both p-values are
        reported either way (``p_welch``, ``p_paired``).

    Returns
    -------
    dict
        The ``step_response`` object of ``analysis.json`` (contracts §4).
    """
    commanded_um = np.asarray(commanded_um, dtype=np.float64)
    depth = np.asarray(region_depth_mm, dtype=np.float64)
    if commanded_um.ndim != 1 or depth.ndim != 2 or depth.shape[0] != commanded_um.shape[0]:
        raise ValueError(f"commanded_um must be (N,) and region_depth_mm (N, R); got "
                         f"{commanded_um.shape} and {depth.shape}")
    n_steps, n_regions = depth.shape
    if n_steps < 2 or n_regions < 2:
        raise ValueError(f"need at least 2 steps and 2 regions, got {n_steps} x {n_regions}")
    if test not in TESTS:
        raise ValueError(f"test must be one of {sorted(TESTS)}, got {test!r}")
    pick = _paired_p if test == "paired" else _step_p
    # displacement of each region relative to the same region at the first position
    disp_um = (depth - depth[0]) * 1000.0
    rel_cmd = commanded_um - commanded_um[0]
    valid = np.isfinite(disp_um)
    counts = valid.sum(axis=1)
    mean_um = np.array([np.mean(row[ok]) if ok.any() else np.nan
                        for row, ok in zip(disp_um, valid, strict=True)])
    std_um = np.array([np.std(row[ok], ddof=1) if ok.sum() > 1 else np.nan
                       for row, ok in zip(disp_um, valid, strict=True)])
    step_depth = np.array([np.mean(row[np.isfinite(row)]) if np.isfinite(row).any() else np.nan
                           for row in depth])

    repeatability_um = None
    frame_std = np.zeros(n_steps)
    n_frames = 1
    if frame_depth_mm is not None:
        frames = np.asarray(frame_depth_mm, dtype=np.float64)
        n_frames = frames.shape[1]
        if frames.shape[0] != n_steps:
            raise ValueError(f"frame_depth_mm must be ({n_steps}, F), got {frames.shape}")
        if n_frames > 1:
            frame_std = np.nanstd(frames, axis=1, ddof=1) * 1000.0
            repeatability_um = float(np.sqrt(np.nanmean(frame_std ** 2)))
    # standard uncertainty of each step's displacement: regions' standard error + repeatability
    u_std = np.sqrt(np.where(counts > 1, std_um ** 2 / np.maximum(counts, 1), np.nan)
                    + frame_std ** 2 / n_frames)

    fit = _linear_fit(rel_cmd, mean_um)
    resolved: list[bool | None] = [None]
    p_values: list[float | None] = [None]
    p_both: list[tuple[float | None, float | None]] = [(None, None)]
    for k in range(1, n_steps):
        move = rel_cmd[k] - rel_cmd[k - 1]
        p_both.append((_step_p(disp_um[k - 1], disp_um[k], move),
                       _paired_p(disp_um[k - 1], disp_um[k], move)))
        p = pick(disp_um[k - 1], disp_um[k], move)
        p_values.append(p)
        resolved.append(None if p is None else bool(p < alpha))
    steps = []
    for k in range(n_steps):
        steps.append({
            "index": k, "commanded_um": float(rel_cmd[k]), "measured_um": _f(mean_um[k]),
            "std_um": _f(std_um[k]), "u_um": _f(K_COVERAGE * u_std[k]),
            "depth_mm": _f(step_depth[k]), "n_regions": int(counts[k]),
            "residual_um": _f(mean_um[k] - (fit["slope"] * rel_cmd[k] + fit["offset_um"]))
            if fit["slope"] is not None else None,
            "resolved": resolved[k], "p_value": p_values[k],
            "p_welch": p_both[k][0], "p_paired": p_both[k][1],
        })
    tested = [r for r in resolved[1:] if r is not None]
    resolved_steps = [abs(rel_cmd[k] - rel_cmd[k - 1]) for k in range(1, n_steps) if resolved[k]]
    by_lag = []
    for lag in range(1, min(max_lag, n_steps - 1) + 1):
        row: dict[str, Any] = {"lag": lag, "step_um": float(np.median(
            np.abs(rel_cmd[lag:] - rel_cmd[:-lag])))}
        for name, fn in (("", pick), ("welch_", _step_p), ("paired_", _paired_p)):
            results = []
            for k in range(lag, n_steps):
                p = fn(disp_um[k - lag], disp_um[k], rel_cmd[k] - rel_cmd[k - lag])
                if p is not None:
                    results.append(p < alpha)
            if not name:
                row["pairs"] = len(results)
            row[f"{name}resolved"] = int(sum(results))
            row[f"{name}resolved_fraction"] = _f(np.mean(results)) if results else None
        by_lag.append(row)
    return {
        "steps": steps,
        "fit": fit,
        "test": TESTS[test].replace("0.01", f"{alpha:g}"),
        "test_name": test,
        "all_resolved": bool(tested) and all(tested) and len(tested) == n_steps - 1,
        "resolved_count": int(sum(tested)),
        "tested_count": len(tested),
        "resolved_fraction": _f(sum(tested) / len(tested)) if tested else None,
        "smallest_resolved_step_um": _f(min(resolved_steps)) if resolved_steps else None,
        "repeatability_um": repeatability_um,
        "frames_per_step": n_frames,
        "regions": n_regions,
        "resolution_by_lag": by_lag,
    }


def _step_p(before: np.ndarray, after: np.ndarray, commanded_um: float) -> float | None:
    """p-value that ``after`` moved from ``before`` in the commanded direction (Welch)."""
    a, b = before[np.isfinite(before)], after[np.isfinite(after)]
    if a.size < 2 or b.size < 2 or commanded_um == 0:
        return None
    alternative = "greater" if commanded_um > 0 else "less"
    if np.std(a) == 0 and np.std(b) == 0:  # identical samples: the test is undefined
        diff = np.mean(b) - np.mean(a)
        return 0.0 if (diff > 0) == (commanded_um > 0) and diff != 0 else 1.0
    result = stats.ttest_ind(b, a, equal_var=False, alternative=alternative)
    return float(result.pvalue)


def _paired_p(before: np.ndarray, after: np.ndarray, commanded_um: float) -> float | None:
    """p-value that the regions moved in the commanded direction (paired t-test)."""
    ok = np.isfinite(before) & np.isfinite(after)
    if ok.sum() < 2 or commanded_um == 0:
        return None
    change = after[ok] - before[ok]
    if np.std(change) == 0:
        mean = float(np.mean(change))
        return 0.0 if mean != 0 and (mean > 0) == (commanded_um > 0) else 1.0
    alternative = "greater" if commanded_um > 0 else "less"
    return float(stats.ttest_1samp(change, 0.0, alternative=alternative).pvalue)


def _linear_fit(x: np.ndarray, y: np.ndarray) -> dict[str, Any]:
    """Least squares y = slope * x + offset with the fit's statistics."""
    ok = np.isfinite(x) & np.isfinite(y)
    empty = {"slope": None, "slope_u": None, "offset_um": None, "offset_u_um": None, "r2": None,
             "residual_rms_um": None, "max_deviation_um": None, "n": int(ok.sum())}
    if ok.sum() < 3 or np.ptp(x[ok]) == 0:
        return empty
    xs, ys = x[ok], y[ok]
    (slope, offset), cov = np.polyfit(xs, ys, 1, cov=True)
    residual = ys - (slope * xs + offset)
    ss_res = float(np.sum(residual ** 2))
    ss_tot = float(np.sum((ys - ys.mean()) ** 2))
    return {
        "slope": float(slope), "slope_u": float(K_COVERAGE * math.sqrt(max(cov[0, 0], 0.0))),
        "offset_um": float(offset),
        "offset_u_um": float(K_COVERAGE * math.sqrt(max(cov[1, 1], 0.0))),
        "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else None,
        "residual_rms_um": float(math.sqrt(ss_res / len(xs))),
        "max_deviation_um": float(np.max(np.abs(residual))),
        "n": int(len(xs)),
    }


def card_table(cards: Sequence[dict[str, Any]], *, tolerance_pct: float) -> list[dict[str, Any]]:
    """The accuracy test: measured card depths against their nominal depths.

    Parameters
    ----------
    cards : sequence of dict
        One per nominal card: ``label``, ``nominal_mm``, ``measured_mm`` (None when no plane
        matched), ``sem_mm`` (standard error of the plane depth), ``repeat_mm`` (frame-to-frame
        std or 0), ``flatness_um``, ``bbox_px``, ``mask``, optionally ``truth_mm``.
    tolerance_pct : float
        Allowed |error| in % of the nominal depth.
    """
    rows = []
    for card in cards:
        measured = card.get("measured_mm")
        nominal = float(card["nominal_mm"])
        row = {"label": card["label"], "nominal_mm": nominal, "measured_mm": _f(measured),
               "tolerance_pct": tolerance_pct, "flatness_um": _f(card.get("flatness_um")),
               "bbox_px": card.get("bbox_px"), "mask": card.get("mask"),
               "n_px": card.get("n_px")}
        if measured is None or not np.isfinite(measured):
            row.update({"u_mm": None, "error_mm": None, "error_pct": None, "status": "FAIL",
                        "note": "no plane matched this card"})
        else:
            u = K_COVERAGE * math.hypot(card.get("sem_mm") or 0.0, card.get("repeat_mm") or 0.0)
            error = measured - nominal
            pct = 100.0 * error / nominal
            row.update({"u_mm": u, "error_mm": error, "error_pct": pct,
                        "status": "PASS" if abs(pct) <= tolerance_pct else "FAIL"})
        truth = card.get("truth_mm")
        if truth is not None and measured is not None and np.isfinite(truth):
            row["truth_mm"] = float(truth)
            row["truth_error_mm"] = float(measured - truth)
            row["truth_error_pct"] = float(100.0 * (measured - truth) / truth)
        rows.append(row)
    return rows


def match_planes(nominal_mm: Sequence[float], found_mm: Sequence[float], *,
                 max_rel: float = 0.05) -> list[int | None]:
    """Match nominal depths to found plane depths one to one (least total |difference|).

    Returns, for each nominal depth, the index of its plane or None (none within ``max_rel``).
    """
    from scipy.optimize import linear_sum_assignment

    nominal = np.asarray(nominal_mm, dtype=np.float64)
    found = np.asarray(found_mm, dtype=np.float64)
    out: list[int | None] = [None] * len(nominal)
    if len(nominal) == 0 or len(found) == 0:
        return out
    cost = np.abs(nominal[:, None] - found[None, :])
    cost = np.where(np.isfinite(cost), cost, 1e12)
    rows, cols = linear_sum_assignment(cost)
    for r, c in zip(rows, cols, strict=True):
        if cost[r, c] <= max_rel * nominal[r]:
            out[r] = int(c)
    return out


def evaluate(criteria: Sequence[Criterion],
             values: dict[str, tuple[float | None, float | None]]) -> tuple[list[dict], str]:
    """Judge each criterion by simple acceptance: the value against the limit.

    This is :func:`inspection.analysis.judge.evaluate` with ``rule="simple"``: each row keeps
    the uncertainty U given in ``values`` (``uncertainty``, ``text``) but U does not move the
    decision. ``margin`` is the distance to the nearest limit, positive inside; a criterion
    PASSes when its margin is >= 0, and one whose value could not be measured (None or not
    finite) FAILs. The verdict is FAIL when any criterion fails, else PASS; with no criteria
    nothing is judged and the verdict is PASS.
    """
    from inspection.analysis.judge import evaluate as judge_evaluate

    return judge_evaluate(criteria, values, rule="simple")


def sweep_values(response: dict[str, Any]) -> dict[str, tuple[float | None, float | None]]:
    """The criterion values of a step response: name -> (measured, expanded uncertainty)."""
    fit = response["fit"]
    return {
        "slope": (fit["slope"], fit["slope_u"]),
        "offset_um": (fit["offset_um"], fit.get("offset_u_um")),
        "r2": (fit["r2"], None),
        "residual_rms_um": (fit["residual_rms_um"], None),
        "max_deviation_um": (fit["max_deviation_um"], None),
        "resolved_fraction": (response["resolved_fraction"], None),
        "smallest_resolved_step_um": (response["smallest_resolved_step_um"], None),
        "repeatability_um": (response["repeatability_um"], None),
    }


def card_values(rows: Sequence[dict[str, Any]]) -> dict[str, tuple[float | None, float | None]]:
    """The criterion values of a card table (largest errors; a missing card makes them None)."""
    found = [r for r in rows if r["measured_mm"] is not None]
    complete = len(found) == len(rows) and rows

    def worst(key: str, ukey: str | None = None) -> tuple[float | None, float | None]:
        if not complete:
            return None, None
        row = max(found, key=lambda r: abs(r[key]) if r[key] is not None else -1)
        value = row[key]
        u = row.get(ukey) if ukey else None
        if ukey == "u_mm" and key == "error_pct" and u is not None:
            u = 100.0 * u / row["nominal_mm"]
        return (abs(value) if value is not None else None), u

    return {
        "max_error_pct": worst("error_pct", "u_mm"),
        "max_error_mm": worst("error_mm", "u_mm"),
        "max_flatness_um": worst("flatness_um"),
        "cards_found": (float(len(found)), None),
    }


_f = finite_or_none


__all__ = ["ALPHA", "K_COVERAGE", "TESTS", "UNCERTAINTY_STATEMENT", "card_table", "card_values",
           "evaluate", "finite_or_none", "match_planes", "step_response", "sweep_values"]
