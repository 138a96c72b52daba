"""The terminal summary of a finished run: the verdict and its numbers from ``analysis.json``."""

from __future__ import annotations

from typing import Any


def verdict_lines(analysis: dict[str, Any]) -> list[str]:
    """A short human summary of ``analysis.json``."""
    lines = [f"{analysis['run_id']}: {analysis['kind']}: verdict {analysis['verdict']}"]
    response = analysis.get("step_response")
    if response:
        fit = response["fit"]
        if fit["slope"] is not None:
            slope = fit.get("slope_text") or f"{fit['slope']:.4f} ± {fit['slope_u']:.4f}"
            k = (response.get("slope_budget") or {}).get("k", 2.0)
            lines.append(f"  slope {slope} (k = {k:.3g}), offset "
                         f"{fit['offset_um']:.2f} µm, R² {fit['r2']:.6f}, residual RMS "
                         f"{fit['residual_rms_um']:.2f} µm, max deviation "
                         f"{fit['max_deviation_um']:.2f} µm")
        rep = response["repeatability_um"]
        lines.append(f"  resolved {response['resolved_count']}/{response['tested_count']} steps "
                     f"({response['test']}); smallest resolved step "
                     f"{response['smallest_resolved_step_um']} µm; repeatability "
                     f"{'n/a (1 frame per step)' if rep is None else f'{rep:.2f} µm'}")
    for card in analysis.get("cards", []):
        if card["measured_mm"] is None:
            lines.append(f"  card {card['label']}: nominal {card['nominal_mm']:.1f} mm: "
                         f"not found: FAIL")
            continue
        truth = ""
        if "truth_error_pct" in card:
            truth = f", vs truth {card['truth_error_pct']:+.4f} %"
        measured = card.get("text") or f"{card['measured_mm']:.3f} ± {card['u_mm']:.3f} mm"
        error = card.get("error_pct_text") or f"{card['error_pct']:+.3f} %"
        k = (card.get("budget") or {}).get("k", 2.0)
        noise = f", noise σ {card['noise_um']:.0f} µm" if card.get("noise_um") else ""
        lines.append(f"  card {card['label']}: {measured} (k = {k:.3g}; nominal "
                     f"{card['nominal_mm']:.1f} mm, error {error}{truth}){noise}, flatness "
                     f"{card['flatness_um']:.0f} µm: {card['status']}")
    fit = analysis.get("calibration_fit")
    if fit and fit.get("rms_px") is not None:
        lines.append(f"  calibration: RMS {fit['rms_px']:.3f} px over {fit['frames_used']} frames, "
                     f"baseline {fit['baseline_mm']:.4f} mm ({fit['baseline_error_pct']:+.3f} %), "
                     f"fx {fit['fx_px']:.1f} px ({fit['fx_error_pct']:+.3f} %) -> {fit['file']}")
    elif fit:
        lines.append(f"  calibration: failed: {fit.get('error')}")
    comparison = analysis.get("truth_comparison")
    if comparison:
        rows = [("whole view", comparison)] + sorted(comparison.get("by_object", {}).items())
        for name, both in rows:
            if both["fused"]["coverage"] is None:  # the object is not in view
                continue
            parts = []
            for key in ("fused", "stereo"):
                c = both[key]
                if c["coverage"] is None or c["rmse_mm"] is None:
                    parts.append(f"{key}: no depth")
                    continue
                parts.append(f"{key}: coverage {100 * c['coverage']:.1f} %, RMSE "
                             f"{c['rmse_mm']:.2f} mm, median |error| "
                             f"{c['median_abs_error_mm']:.2f} mm, within 1 % "
                             f"{100 * c['within_1pct']:.1f} %")
            lines.append(f"  vs truth, {name}: " + "; ".join(parts))
    for c in analysis.get("criteria", []):
        measured = "n/a" if c["measured"] is None else (
            c.get("text") or f"{c['measured']:.6g} {c['unit']}")
        lines.append(f"  {c['name']}: {measured}, limit {c['comparison']} {c['limit']}: "
                     f"{c['status']}" + (f" ({c['note']})" if c.get("note") else ""))
    return lines


__all__ = ["verdict_lines"]
