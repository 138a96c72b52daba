"""The budget of each result of a run and the criteria judged with it.

:mod:`inspection.analysis.budget` holds the GUM primitives; this module applies them to the
rows of a run's journal: a plane's (or card's) depth at its centre, each step's displacement and
the sweep's slope, each plane's flatness; and judges every acceptance criterion with the recipe's
decision rule (``guarded``, ISO 14253-1, or ``simple`` acceptance).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

import inspection.analysis.budget as gum
from inspection.analysis.sweep_budget import judge_sweep
from inspection.recipe import Criterion
from runformat import finite_or_none as _f

STATEMENT = (
    "Each result carries a budget (JCGM 100, GUM). A plane's depth: the spatially correlated "
    "per-pixel noise of its region (σ of the plane's residuals over √n_eff, n_eff the smaller "
    "of the autocorrelation's and the block means' estimate), the plane model's misfit beyond "
    "the noise (a quadratic surface against the plane), the trimming threshold's effect, the "
    "pull of the pixels within the matching reach of a found region's outline beyond the "
    "noise, for fused depth the fused plane against the stereo plane, the repeatability "
    "across frames, "
    "and the calibration (standard uncertainties of the baseline and the rectified focal length "
    "declared by the calibration file; depth scales with f·B). A sweep step's displacement: "
    "what does not cancel between the two steps (the spread of the regions' displacements and "
    "the frame-to-frame repeatability), the calibration; the slope adds the stage (encoder "
    "quantisation, the actuator's specified bidirectional repeatability) and the scatter about "
    "the line. U = k·u_c with k = 2, or Student's t for the Welch–Satterthwaite degrees of "
    "freedom where a type-A component rests on few; components are taken as uncorrelated. "
    "Flatness is judged only where the region's per-pixel noise alone would read below the "
    "limit. A region without stereo support (the prior alone) or with too few pixels to "
    "evaluate its noise is not measured: no value with a U is stated for it."
)


# --- one region's depth ---------------------------------------------------------------------
def depth_budget(region: dict[str, Any], cal: dict[str, Any], *,
                 quantity: str = "plane depth at the region's centre") -> dict[str, Any]:
    """Budget of a region's plane depth (mm) from its journal row (``fit_regions``)."""
    depth = region.get("depth_mm")
    comps = _region_components(region, unit="mm", scale=1e-3)
    cal_comps, warns = gum.calibration_components(depth or 0.0, "mm", cal)
    if len([d for d in region.get("frame_depths_mm") or [] if d is not None]) < 2:
        warns = [*warns, "one frame: the frame-to-frame repeatability is not evaluated and "
                         "not in U (the common-mode noise of a region shows only across frames; "
                         "capture 3 or more)"]
    b = gum.combine(quantity, depth, "mm", comps + cal_comps, warnings_=warns)
    b["measured"] = True
    why = None
    if any(c["name"].startswith("measurement method") and c["u"] is None for c in comps):
        # the fused depth rests on the monocular prior alone: no measurement, no U; abstain
        b["warnings"].append("fused depth without stereo support in this region: the monocular "
                             "prior's error cannot be evaluated, no U is stated and the depth "
                             "is not reported as measured")
        why = "no stereo support; the prior alone reads {}"
    elif depth is not None and comps[0]["u"] is None:
        b["warnings"].append(f"{region.get('n_px')} px in the region: too few to evaluate its "
                             f"per-pixel noise, no U is stated and the depth is not reported "
                             f"as measured")
        why = f"{region.get('n_px')} px, too few to evaluate the noise; the fit reads {{}}"
    if why is not None:
        reads = gum.format_measurement(depth, None, "mm")
        b.update({"U": None, "u_c_partial": b["u_c"], "u_c": None, "measured": False,
                  "text": f"not measured ({why.format(reads)})"})
    return b


def _region_components(region: dict[str, Any], *, unit: str, scale: float) -> list[dict]:
    """Noise, misfit, trimming, method and repeatability of a region's depth in ``unit``.

    ``scale`` converts µm to ``unit``. With several frames the repeatability ``s/√F`` takes
    the frame-to-frame part of the per-pixel noise, which keeps only its part common to every
    frame (``√max(u² − s², 0)``), so the sensor noise is not counted twice.
    """
    noise, n_eff = region.get("noise_um"), region.get("n_eff")
    frames = [d for d in region.get("frame_depths_mm") or [] if d is not None]
    s_um = float(np.std(frames, ddof=1)) * 1000.0 if len(frames) > 1 else None
    comps = []
    if noise is not None and n_eff:
        u = noise / math.sqrt(n_eff)
        note = (f"σ = {noise:.3g} µm per pixel over {region.get('n_px')} px, correlation area "
                f"{region.get('corr_area_px') or 1:.3g} px → n_eff = {n_eff:.0f}; u = σ/√n_eff")
        if s_um is not None and region.get("u_pattern_um") is not None:
            u = float(region["u_pattern_um"])
            note += (f" = {region.get('u_single_um', 0.0):.3g} µm on one frame, of it the "
                     f"part the same on every frame (the frames' mean residual map): "
                     f"{u:.3g} µm; the rest is in the repeatability")
        elif s_um is not None:
            note += f" = {u:.3g} µm, less the frame-to-frame part s = {s_um:.3g} µm"
            u = math.sqrt(max(u * u - s_um * s_um, 0.0))
        comps.append(gum.component("per-pixel noise, spatially correlated", scale * u,
                                   unit=unit, note=note))
    else:
        comps.append(gum.component("per-pixel noise, spatially correlated", None, unit=unit,
                                   note="no residuals to evaluate"))
    misfit, misfit_sd = region.get("misfit_um"), region.get("misfit_sd_um") or 0.0
    beyond = None if misfit is None else math.sqrt(max(misfit ** 2 - misfit_sd ** 2, 0.0))
    comps.append(gum.component(
        "plane model misfit", None if beyond is None else scale * beyond / math.sqrt(3.0),
        unit=unit, kind="B",
        note="quadratic surface vs plane at the centre: " + (
            "-" if misfit is None else f"Δ = {misfit:+.3g} µm, {misfit_sd:.3g} µm of it "
                                       f"expected from the noise; the excess rectangular")))
    if region.get("trim_sensitivity_um") is not None:
        trim = float(region["trim_sensitivity_um"])
        comps.append(gum.component(
            "trimming of outliers", scale * trim / math.sqrt(3.0), unit=unit, kind="B",
            note=f"centre depth moves {trim:.3g} µm with the trimming threshold ×0.75 / ×1.5; "
                 f"rectangular"))
    if region.get("edge_sensitivity_um") is not None:
        comps.append(_edge_component(region, frames=max(len(frames), 1), unit=unit,
                                     scale=scale))
    if "stereo_share" in region:  # measured on the fused depth: the method's own component
        comps.append(_method_component(region, unit=unit, scale=scale))
    if s_um is not None:
        comps.append(gum.component("repeatability across frames",
                                   scale * s_um / math.sqrt(len(frames)), unit=unit,
                                   dof=len(frames) - 1,
                                   note=f"s = {s_um:.3g} µm over {len(frames)} frames; u = s/√F"))
    else:
        comps.append(gum.component("repeatability across frames", None, unit=unit,
                                   note="one frame: not evaluated (the per-pixel noise "
                                        "includes that frame's noise)"))
    return comps


def _edge_component(region: dict[str, Any], *, frames: int, unit: str,
                    scale: float) -> dict[str, Any]:
    """The edge pixels' pull on the depth beyond what the noise explains, rectangular.

    ``edge_sensitivity_um`` is Δ, how far the depth moves without the pixels within the
    matching reach of the outline (the plane's tilt kept; ``sensitivity.edge_sensitivity``),
    averaged over the F frames. The noise alone gives Δ a spread
    ``s_Δ = u₁·√((1/kept − 1)/F)`` (``u₁ = σ/√n_eff``, one frame); the excess
    ``√max(Δ² − s_Δ², 0)`` is the half-width of a rectangular distribution (``/√3``).
    """
    delta = float(region["edge_sensitivity_um"])
    kept = float(region.get("edge_kept") or 1.0)
    noise, n_eff = region.get("noise_um"), region.get("n_eff")
    u1 = noise / math.sqrt(n_eff) if noise is not None and n_eff else 0.0
    s_delta = u1 * math.sqrt(max(1.0 / max(kept, 1e-6) - 1.0, 0.0) / frames)
    excess = math.sqrt(max(delta * delta - s_delta * s_delta, 0.0))
    return gum.component(
        "edge pixels (outline within the matching reach)", scale * excess / math.sqrt(3.0),
        unit=unit, kind="B",
        note=f"the depth moves Δ = {delta:+.3g} µm without the pixels within "
             f"{region.get('edge_erode_px', '-')} px of the outline ({100 * kept:.0f} % kept, "
             f"tilt kept, mean of {frames} frame(s)); {s_delta:.3g} µm of it expected from "
             f"the noise; the excess rectangular")


#: the least share of a region's pixels with a stereo depth for the fused-vs-stereo comparison
MIN_STEREO_SHARE = 0.05


def _method_component(region: dict[str, Any], *, unit: str, scale: float) -> dict[str, Any]:
    """Fused against stereo depth of the region's plane, rectangular (u = |Δ|/√3).

    The fused map (eq. 3–8) fills the region from the monocular prior where stereo has no
    match; its plane can differ from the stereo plane it rests on, and that difference is the
    method's own, data-derived, uncertainty. Without stereo in the region it is not evaluable.
    """
    name = "measurement method: fused vs stereo depth"
    stereo, depth = region.get("stereo_depth_mm"), region.get("depth_mm")
    share = float(region.get("stereo_share") or 0.0)
    if stereo is None or depth is None or share < MIN_STEREO_SHARE:
        return gum.component(name, None, unit=unit, kind="B",
                             note=f"stereo covers {100 * share:.1f} % of the region: the fused "
                                  f"depth rests on the prior alone, not evaluated")
    delta_um = (depth - stereo) * 1000.0
    return gum.component(name, scale * abs(delta_um) / math.sqrt(3.0), unit=unit, kind="B",
                         note=f"Δ = {delta_um:+.3g} µm over the {100 * share:.0f} % of the "
                              f"region with stereo; rectangular (u = |Δ|/√3)")


# --- cards ----------------------------------------------------------------------------------
def judge_cards(cards: list[dict[str, Any]], regions: list[dict[str, Any]],
                cal: dict[str, Any], *, rule: str) -> None:
    """Add each card's depth budget and judge its error against the tolerance (in place)."""
    by_label = {r.get("label"): r for r in regions}
    for card in cards:
        region = by_label.get(card["label"])
        if card.get("measured_mm") is None or region is None:
            continue
        b = depth_budget(region, cal, quantity=f"depth of card {card['label']}")
        card["budget"] = b
        card["u_mm"] = b["U"]
        card["u_pct"] = None if b["U"] is None else 100.0 * b["U"] / card["nominal_mm"]
        card["text"] = b["text"]
        card["error_text"] = gum.format_measurement(card["error_mm"], b["U"], "mm")
        card["error_pct_text"] = gum.format_measurement(card["error_pct"], card["u_pct"], "%")
        margin = card["tolerance_pct"] - abs(card["error_pct"])
        card["status"] = (gum.decide(margin, card["u_pct"], rule) if b["measured"]
                          else gum.NOT_MEASURABLE)
        for key in ("noise_um", "n_eff"):
            card[key] = region.get(key)


# --- planes and flatness --------------------------------------------------------------------
def noise_ptv_um(noise_um: float | None, n_eff: float | None) -> float | None:
    """Expected peak-to-valley of the noise alone: ``2σ·√(2 ln n_eff)`` (Gaussian extremes)."""
    if noise_um is None or not n_eff:
        return None
    return 2.0 * noise_um * math.sqrt(2.0 * math.log(max(n_eff, 2.0)))


def plane_entry(region: dict[str, Any], cal: dict[str, Any]) -> dict[str, Any]:
    """Budget, per-pixel noise and the noise's own peak-to-valley of a plane (for ``planes``)."""
    b = depth_budget(region, cal)
    return {"budget": b, "depth_text": b["text"], "measured": b["measured"],
            "noise_um": region.get("noise_um"),
            "n_eff": region.get("n_eff"),
            "noise_ptv_um": noise_ptv_um(region.get("noise_um"), region.get("n_eff"))}


def flatness_status(ptv_um: float | None, noise_ptv: float | None, limit_um: float, *,
                    rule: str) -> tuple[str, str]:
    """Judge a flatness against ``limit_um``: (status, note); NOT MEASURABLE at high noise."""
    if ptv_um is None:
        return "FAIL", "not measured"
    if noise_ptv is None:
        return gum.NOT_CONCLUSIVE, "per-pixel noise unknown"
    if noise_ptv >= limit_um:
        return gum.NOT_MEASURABLE, (f"not measurable at this noise: the noise alone reads "
                                    f"{noise_ptv:.3g} µm peak-to-valley, limit {limit_um:g} µm")
    return gum.decide(limit_um - ptv_um, noise_ptv, rule), (
        f"U = the noise's own peak-to-valley, {noise_ptv:.3g} µm")


# --- criteria -------------------------------------------------------------------------------
def evaluate(criteria: Sequence[Criterion], values: dict[str, tuple[float | None, float | None]],
             *, rule: str, budgets: dict[str, dict] | None = None,
             flatness: list[tuple[str, float | None, float | None]] | None = None
             ) -> tuple[list[dict], str]:
    """Judge each criterion with its U and the decision rule; the verdict.

    ``flatness`` lists (region, ptv_um, noise_ptv_um) for ``max_flatness_um``. The verdict is
    FAIL when a criterion fails, NOT CONCLUSIVE when none fails but one is not conclusive or
    not measurable, PASS when all pass (and there is at least one).
    """
    rows = []
    for criterion in criteria:
        measured, U = values.get(criterion.name, (None, None))
        row = {"name": criterion.name, "description": criterion.description,
               "measured": _f(measured), "uncertainty": _f(U), "unit": criterion.unit,
               "limit": list(criterion.limit) if isinstance(criterion.limit, tuple)
               else criterion.limit, "comparison": criterion.comparison, "rule": rule,
               "text": gum.format_measurement(measured, U, criterion.unit)}
        if budgets and criterion.name in budgets:
            row["budget"] = budgets[criterion.name]
        if measured is None or not np.isfinite(measured):
            row.update({"margin": None, "status": "FAIL", "note": "not measured"})
            rows.append(row)
            continue
        if criterion.comparison == "<=":
            margin = criterion.limit - measured
        elif criterion.comparison == ">=":
            margin = measured - criterion.limit
        else:
            lo, hi = criterion.limit
            margin = min(measured - lo, hi - measured)
        row["margin"] = float(margin)
        if criterion.name == "max_flatness_um" and flatness and criterion.comparison == "<=":
            judged = [(name, *flatness_status(p, n, float(criterion.limit), rule=rule))
                      for name, p, n in flatness]
            statuses = [s for _, s, _ in judged]
            worst = next((j for j in judged if j[1] == "FAIL"), None) or next(
                (j for j in judged if j[1] == gum.NOT_MEASURABLE), None) or next(
                (j for j in judged if j[1] == gum.NOT_CONCLUSIVE), None)
            row["regions"] = [{"region": n, "status": s, "note": t} for n, s, t in judged]
            row["status"] = worst[1] if worst else "PASS"
            if worst:
                row["note"] = f"{worst[0]}: {worst[2]}"
            noise = [n for _, _, n in flatness if n is not None]
            if noise:
                row["noise_ptv_um"] = max(noise)
            if "FAIL" in statuses:
                row["status"] = "FAIL"
        else:
            row["status"] = gum.decide(margin, U, rule)
            if U is None:
                row["note"] = "no uncertainty evaluated for this quantity: judged on the value"
        rows.append(row)
    if not rows:
        return rows, "PASS"
    statuses = {r["status"] for r in rows}
    if "FAIL" in statuses:
        return rows, "FAIL"
    if statuses - {"PASS"}:
        return rows, gum.NOT_CONCLUSIVE
    return rows, "PASS"



__all__ = ["STATEMENT", "depth_budget", "evaluate", "flatness_status", "judge_cards",
           "judge_sweep", "noise_ptv_um", "plane_entry"]
