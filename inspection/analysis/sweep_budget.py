"""The budgets of a sweep: each step's displacement and the step response's slope.

A displacement is the mean over the R regions of each region's change from the reference step:
what does not cancel between the two steps is in its budget; the slope propagates the steps'
components with the least-squares weights and adds the scatter about the line, the calibration
and the stage (JCGM 100; the primitives are in :mod:`inspection.analysis.budget`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

import inspection.analysis.budget as gum


def judge_sweep(response: dict[str, Any], steps: list[dict[str, Any]], cal: dict[str, Any],
                actuator: str | None) -> None:
    """Budgets of each step's displacement and of the slope, into ``response`` (in place).

    A displacement is the mean over the R regions of each region's change from the reference
    step. The regions' fixed errors (the noise pattern of their texture, the plane misfit,
    the trimming) are the same at both steps and cancel; what does not cancel shows as the
    spread of the regions' displacements (type A, ``s/√R``, R − 1 degrees of freedom) and as
    the frame-to-frame repeatability of the regions' mean at both steps.
    """
    frames = max(len(r.get("frame_depths_mm") or [1]) for s in steps for r in s["regions"])
    names = [r["region"] for r in steps[0].get("regions", [])]
    repeat_u = []
    for entry in steps:
        by_name = {r["region"]: r for r in entry.get("regions", [])}
        per_frame = [by_name[n].get("frame_depths_mm") or [] for n in names if n in by_name]
        usable = [f for f in per_frame if len(f) == frames and None not in f]
        if frames > 1 and len(usable) > 0:
            means = np.mean(np.array(usable, dtype=np.float64), axis=0) * 1000.0
            repeat_u.append(float(np.std(means, ddof=1)) / math.sqrt(frames))
        else:
            repeat_u.append(None)
    # each region's own frame-to-frame variance (pooled): it is in the spread of the regions'
    # displacements and, averaged over the regions, in the repeatability of their mean
    region_var = [float(np.var(f, ddof=1)) * 1e6 for entry in steps for r in entry["regions"]
                  if len(f := [d for d in r.get("frame_depths_mm") or [] if d is not None]) > 1]
    s_region2 = float(np.mean(region_var)) if region_var else 0.0
    # the repeatability is the instrument's: pooled over the steps, N·(F − 1) degrees of freedom
    known = [u for u in repeat_u if u is not None]
    pooled = float(np.sqrt(np.mean(np.square(known)))) if known else None
    rep_dof = len(known) * (frames - 1) if known else None
    rep_note = (f"the regions' mean, s/√F pooled over {len(known)} steps" if pooled is not None
                else "one frame per step: not evaluated")
    # the same from the regions' own frame-to-frame scatter, as if independent: R·N·(F − 1)
    # degrees of freedom against N·(F − 1). The regions' mean scatters at least this much
    # unless their frame noise cancels between regions, which nothing in a camera makes it do;
    # with few frames and steps the observed scatter alone can come out far lower by chance
    n_regions_max = max((len(s.get("regions", [])) for s in steps), default=0)
    if pooled is not None and region_var and n_regions_max > 1:
        independent = math.sqrt(s_region2 / n_regions_max / frames)
        if independent > pooled:
            rep_note = (f"the regions' own frame-to-frame s = {math.sqrt(s_region2):.3g} µm "
                        f"pooled over {len(region_var)} region-steps, /√(R·F) with R = "
                        f"{n_regions_max}: above the regions' mean's own s/√F pooled over "
                        f"{len(known)} steps ({pooled:.3g} µm, {rep_dof} degrees of freedom)")
            pooled, rep_dof = independent, len(region_var) * (frames - 1)
    repeat_u = [pooled] * len(repeat_u)
    spread_u: list[float | None] = []
    for k, step in enumerate(response["steps"]):
        n = step.get("n_regions") or 0
        spread = step.get("std_um")
        spread_u.append(math.sqrt(max(spread ** 2 / n - 2.0 * s_region2 / (frames * n), 0.0))
                        if spread is not None and n > 1 and k else None)
        if k == 0 or step.get("measured_um") is None:
            step["budget"] = None
            step["text"] = "reference"
            continue
        comps = [
            gum.component("spread of the regions' displacements", spread_u[k], unit="um",
                          dof=max(n - 1, 1),
                          note=f"s = {spread:.3g} µm over R = {n} regions; u = s/√R (the "
                               f"regions' fixed errors cancel in a displacement; what does "
                               f"not cancel spreads them), less the regions' own "
                               f"frame-to-frame part 2·{math.sqrt(s_region2):.3g}²/(F·R) µm², "
                               f"counted in the repeatability" if spread is not None else ""),
            gum.component("repeatability across frames, this step", repeat_u[k], unit="um",
                          dof=rep_dof, note=rep_note),
            gum.component("repeatability across frames, reference step", repeat_u[0],
                          unit="um", c=-1.0, dof=rep_dof, note=rep_note),
        ]
        cal_comps, warns = gum.calibration_components(step["measured_um"], "um", cal)
        b = gum.combine(f"displacement of step {k}", step["measured_um"], "um",
                        comps + cal_comps, warnings_=warns)
        step["budget"] = b
        step["u_um"] = b["U"]
        step["text"] = b["text"]
    fit = response["fit"]
    if fit.get("slope") is None:
        return
    x = np.array([s["commanded_um"] for s in response["steps"]], dtype=np.float64)
    ok = np.array([s["measured_um"] is not None for s in response["steps"]])
    w = np.zeros_like(x)
    xs = x[ok]
    w[ok] = (xs - xs.mean()) / np.sum((xs - xs.mean()) ** 2)
    norm = float(np.sqrt(np.sum(w ** 2)))
    spread = np.array([u or 0.0 for u in spread_u])
    rep = np.array([u or 0.0 for u in repeat_u])

    def weighted(u: np.ndarray) -> float:
        return float(np.sqrt(np.sum((w * u) ** 2)) / norm) if norm > 0 else 0.0

    slope = float(fit["slope"])
    n_regions = max(int(response.get("regions") or 2), 2)
    comps = [
        gum.component("spread of the regions' displacements (per step, weighted RMS)",
                      weighted(spread), unit="um", c=norm, dof=n_regions - 1,
                      note="sensitivity √Σw², w = least-squares weights of the slope (the "
                           "reference step cancels: Σw = 0)"),
        gum.component("repeatability across frames (per step)",
                      weighted(rep) if pooled is not None else None, unit="um", c=norm,
                      dof=rep_dof, note=rep_note),
    ]
    explained = math.sqrt(sum(c["contribution"] ** 2 for c in comps
                              if c["contribution"] is not None))
    fit_se = (fit.setdefault("slope_u_fit", fit.get("slope_u")) or 0.0) / 2.0
    excess = math.sqrt(max(fit_se ** 2 - explained ** 2, 0.0))
    comps.append(gum.component(
        "scatter about the line beyond the above (type A)", excess, unit="1",
        dof=max(int(ok.sum()) - 2, 1),
        note=f"the fit's own standard error {fit_se:.2g} (n − 2 = {int(ok.sum()) - 2} degrees of "
             f"freedom) less what the components above explain"))
    cal_comps, warns = gum.calibration_components(slope, "1", cal)
    comps += cal_comps
    spec = gum.stage_spec(actuator)
    if spec is None:
        warns.append(f"no declared specification for actuator {actuator!r}: the stage's "
                     f"uncertainty is not included")
        comps.append(gum.component("stage position", None, unit="um", kind="B",
                                   note="actuator specification not declared"))
    else:
        u_q, u_r = gum.stage_position_u_um(spec)
        comps += [
            gum.component("stage: encoder quantisation", u_q, unit="um", c=slope * norm,
                          kind="B", note=f"one count {1000.0 / spec['counts_per_mm']:.4g} µm, "
                                         f"u = q/√12 per position"),
            gum.component("stage: bidirectional repeatability", u_r, unit="um", c=slope * norm,
                          kind="B", note=f"{spec['source']}; rectangular, u = a/√3 per "
                                         f"position"),
        ]
    b = gum.combine("step response slope", slope, "1", comps, warnings_=warns)
    response["slope_budget"] = b
    fit["slope_u"] = b["U"]
    fit["slope_text"] = b["text"]


__all__ = ["judge_sweep"]
