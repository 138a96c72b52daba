"""Uncertainty budgets: correlated noise, decisions, rounding, calibration and the judged run."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from inspection.analysis import budget as gum
from inspection.analysis import judge
from inspection.recipe import Criterion


def _field(sigma_px: float, seed: int, shape=(240, 320), noise_um=50.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    field = rng.normal(0.0, 1.0, shape)
    if sigma_px > 0:
        field = gaussian_filter(field, sigma_px)
    return field * (noise_um / field.std())


def _depth_u(residual: np.ndarray) -> float:
    noise = gum.region_noise(residual)
    region = {"depth_mm": 220.0, "noise_um": noise["noise_um"], "n_eff": noise["n_eff"],
              "n_px": noise["n_px"], "corr_area_px": noise["corr_area_px"],
              "misfit_um": 0.0, "frame_depths_mm": [220.0]}
    cal = gum.calibration_uncertainty({"T": [-4.0, 0, 0], "left": {"K": [[4000, 0, 600]]},
                                       "metadata": {"uncertainty": {
                                           "baseline_mm": 0.0, "rectified_focal_px": 0.0}}})
    return judge.depth_budget(region, cal)["U"]


def test_white_noise_counts_every_pixel():
    residual = _field(0.0, seed=1)
    noise = gum.region_noise(residual)
    assert noise["noise_um"] == pytest.approx(50.0, rel=0.01)
    assert noise["n_px"] / noise["n_eff_acf"] == pytest.approx(1.0, abs=0.05)
    # the block estimate is noisier (16+ blocks) and the smaller n_eff is kept
    assert 1.0 <= noise["corr_area_px"] < 1.5
    # U = 2 σ / √N (mm), within the block estimate's spread
    assert _depth_u(residual) == pytest.approx(2 * 0.050 / math.sqrt(residual.size), rel=0.25)


@pytest.mark.parametrize("sigma_px", [1.5, 2.5])
def test_correlated_noise_widens_u_by_the_square_root_of_the_correlation_area(sigma_px):
    # a Gaussian-filtered white field has correlation exp(-r²/4s²): area 4πs², so U grows by
    # √(4π) s over white noise of the same per-pixel σ
    expected = math.sqrt(4 * math.pi) * sigma_px
    ratios = [_depth_u(_field(sigma_px, seed)) / _depth_u(_field(0.0, seed)) for seed in (2, 3)]
    assert np.mean(ratios) == pytest.approx(expected, rel=0.2)


def test_noise_of_a_sparse_masked_region():
    residual = _field(1.0, seed=4)
    residual[::3, :] = np.nan  # a third of the rows unmeasured
    noise = gum.region_noise(residual)
    assert noise["n_px"] == np.isfinite(residual).sum()
    assert 5.0 < noise["corr_area_px"] < 25.0  # 4π for s = 1, within the estimator's spread


def test_a_quadratic_surface_shows_as_misfit():
    v, u = np.mgrid[0:101, 0:101] / 50.0 - 1.0
    bowl = 30.0 * (u ** 2 + v ** 2)
    residual = bowl - bowl.mean()  # what a plane fit leaves of a bowl: its mean level removed
    # the bowl's bottom (0 at the centre) lies its mean below the fitted plane
    assert gum.region_noise(residual)["misfit_um"] == pytest.approx(-bowl.mean(), rel=1e-9)
    flat = _field(0.0, seed=5)
    assert abs(gum.region_noise(flat)["misfit_um"]) < 3 * 50.0 / math.sqrt(flat.size) * 3


def test_decision_rule_three_outcomes():
    assert gum.decide(0.30, 0.10) == "PASS"
    assert gum.decide(-0.30, 0.10) == "FAIL"
    assert gum.decide(0.05, 0.10) == gum.NOT_CONCLUSIVE
    assert gum.decide(-0.05, 0.10) == gum.NOT_CONCLUSIVE
    assert gum.decide(0.05, 0.10, "simple") == "PASS"
    assert gum.decide(-0.05, 0.10, "simple") == "FAIL"
    with pytest.raises(ValueError, match="decision rule"):
        gum.decide(0.1, 0.1, "lenient")


def test_evaluate_judges_with_u_and_gives_the_verdict():
    crit = [Criterion("slope", "within", (0.98, 1.02), "1", "slope")]
    rows, verdict = judge.evaluate(crit, {"slope": (1.0022, 0.0023)}, rule="guarded")
    assert (rows[0]["status"], verdict, rows[0]["text"]) == ("PASS", "PASS", "1.0022 ± 0.0023")
    rows, verdict = judge.evaluate(crit, {"slope": (1.019, 0.004)}, rule="guarded")
    assert (rows[0]["status"], verdict) == (gum.NOT_CONCLUSIVE, gum.NOT_CONCLUSIVE)
    rows, verdict = judge.evaluate(crit, {"slope": (1.019, 0.004)}, rule="simple")
    assert verdict == "PASS"
    rows, verdict = judge.evaluate(crit, {"slope": (1.03, 0.004)}, rule="guarded")
    assert verdict == "FAIL"


def test_flatness_is_not_measurable_at_high_noise():
    crit = [Criterion("max_flatness_um", "<=", 500.0, "um", "flatness")]
    noisy = judge.noise_ptv_um(100.0, 1000.0)  # 2·100·√(2 ln 1000) ≈ 743 µm > 500
    rows, verdict = judge.evaluate(crit, {"max_flatness_um": (800.0, None)}, rule="guarded",
                                   flatness=[("plane-0", 800.0, noisy)])
    assert rows[0]["status"] == gum.NOT_MEASURABLE
    assert "not measurable at this noise" in rows[0]["note"]
    assert verdict == gum.NOT_CONCLUSIVE
    quiet = judge.noise_ptv_um(5.0, 1000.0)
    rows, verdict = judge.evaluate(crit, {"max_flatness_um": (120.0, None)}, rule="guarded",
                                   flatness=[("plane-0", 120.0, quiet)])
    assert (rows[0]["status"], verdict) == ("PASS", "PASS")


@pytest.mark.parametrize("value, U, text", [
    (1.00222, 0.00234321, ("1.0022", "0.0023")),
    (219.83126, 0.2512, ("219.83", "0.25")),
    (0.4049, 0.0996, ("0.40", "0.10")),     # U rounds up to 0.10: one place less
    (12345.0, 1234.0, ("12300", "1200")),
    (-2.815, 0.15, ("-2.82", "0.15")),      # half up
    (5.0, None, ("5", None)),
    (0.409499, None, ("0.4095", None)),     # no U: four significant digits
])
def test_rounding_to_two_significant_digits_of_u(value, U, text):
    assert gum.round_measurement(value, U) == text


def test_format_uses_unit_symbols():
    assert gum.format_measurement(12.04, 3.14, "um") == "12.0 ± 3.1 µm"
    assert gum.format_measurement(219.831, 0.25, "mm") == "219.83 ± 0.25 mm"
    assert gum.format_measurement(0.4, 0.12, "%") == "0.40 ± 0.12 %"
    assert gum.format_measurement(None, 0.1, "mm") == "not measured"


def test_missing_calibration_uncertainty_is_a_visible_line():
    cal = gum.calibration_uncertainty({"T": [-4.0, 0, 0], "left": {"K": [[4000, 0, 600]]}})
    assert not cal["declared"]
    b = judge.depth_budget({"depth_mm": 220.0, "noise_um": 10.0, "n_eff": 100.0}, cal)
    line = [c for c in b["components"] if c["name"].startswith("calibration")]
    assert line and line[0]["u"] is None and "not declared" in line[0]["note"]
    assert b["warnings"][0] == gum.NOT_DECLARED


def test_declared_calibration_scales_depth():
    cal = gum.calibration_uncertainty({"T": [-4.0, 0, 0], "left": {"K": [[4000, 0, 600]]},
                                       "metadata": {"uncertainty": {
                                           "method": "fit", "baseline_mm": 0.004,
                                           "rectified_focal_px": 4.0}}})
    assert cal["rel_baseline"] == pytest.approx(1e-3) and cal["rel_focal"] == pytest.approx(1e-3)
    b = judge.depth_budget({"depth_mm": 250.0, "noise_um": 0.0, "n_eff": 100.0}, cal)
    # 250 mm × √(1e-3² + 1e-3²) = 0.354 mm standard, U = 0.707 mm
    assert b["U"] == pytest.approx(2 * 250.0 * math.sqrt(2) * 1e-3, rel=1e-6)


def test_virtual_rig_declares_its_exact_calibration():
    from inspection.cameras.virtual.geometry import default_geometry

    unc = default_geometry().metadata()["uncertainty"]
    assert unc["baseline_mm"] == 0.0 and unc["rectified_focal_px"] == 0.0
    assert "exact" in unc["method"] and len(unc["left"]["dist"]) == 5


def test_stage_spec_for_the_z9_actuators():
    spec = gum.stage_spec("Z925")
    u_q, u_r = gum.stage_position_u_um(spec)
    assert u_q == pytest.approx(0.02894 / math.sqrt(12), rel=1e-3)
    assert u_r == pytest.approx(1.5 / math.sqrt(3))
    assert gum.stage_spec("XYZ") is None


def test_recipe_names_its_decision_rule():
    from pathlib import Path

    from inspection.errors import RecipeError
    from inspection.recipe import parse_recipe

    path = Path(__file__).resolve().parents[2] / "recipes" / "card-depth.toml"
    text = path.read_text(encoding="utf-8")
    assert parse_recipe(text, source=path).decision_rule == "guarded"
    simple = parse_recipe(text + 'decision_rule = "simple"\n', source=path)
    assert simple.decision_rule == "simple" and len(simple.acceptance) == 2
    with pytest.raises(RecipeError, match="acceptance.decision_rule"):
        parse_recipe(text + 'decision_rule = "lenient"\n', source=path)


def test_few_frames_widen_k_by_welch_satterthwaite():
    region = {"depth_mm": 250.0, "noise_um": 50.0, "n_eff": 1e6, "misfit_um": 0.0,
              "frame_depths_mm": [250.00, 250.03, 249.97]}
    cal = gum.calibration_uncertainty(None)
    b = judge.depth_budget(region, cal)
    rep = [c for c in b["components"] if c["name"] == "repeatability across frames"][0]
    assert rep["dof"] == 2 and rep["u"] == pytest.approx(0.03 / math.sqrt(3), rel=1e-6)
    # the repeatability dominates: ν_eff ≈ 2, k = t(0.97725, 2) ≈ 4.53
    assert b["nu_eff"] == pytest.approx(2.0, rel=0.05)
    assert b["k"] == pytest.approx(4.53, abs=0.05)
    assert not any("one frame" in w for w in b["warnings"])
    one = judge.depth_budget({**region, "frame_depths_mm": [250.0]}, cal)
    assert one["k"] == 2.0 and any("one frame" in w for w in one["warnings"])


def _sweep_journal(noise_um: float, frames: int = 2, seed: int = 0):
    """A synthetic sweep journal: 4 x 4 regions at 212.5 mm moved by 30 µm steps."""
    rng = np.random.default_rng(seed)
    fixed = rng.normal(0.0, 20.0, 16)  # per-region fixed errors, µm: cancel in displacements
    steps = []
    for k in range(5):
        regions = []
        for j in range(16):
            depth = [212.5 + (30.0 * k + fixed[j] + rng.normal(0.0, noise_um)) / 1000.0
                     for _ in range(frames)]
            regions.append({"region": f"r{j // 4}c{j % 4}", "depth_mm": float(np.mean(depth)),
                            "frame_depths_mm": depth, "noise_um": 100.0, "n_eff": 400.0,
                            "misfit_um": 3.0})
        steps.append({"index": k, "commanded_mm": 0.03 * k, "measured_mm": 0.03 * k,
                      "regions": regions})
    return steps


def test_sweep_budget_uses_what_does_not_cancel():
    from inspection.analysis.run import sweep_response

    steps = _sweep_journal(noise_um=2.0)
    response = sweep_response(steps)
    cal = gum.calibration_uncertainty(None)
    judge.judge_sweep(response, steps, cal, "Z925")
    step = response["steps"][2]
    names = [c["name"] for c in step["budget"]["components"]]
    assert names[0] == "spread of the regions' displacements"
    # the 20 µm fixed per-region errors cancel: the displacement's u is near 2·√(1/2)·√2/4 µm
    assert step["budget"]["u_c"] < 1.5
    assert step["text"] == gum.format_measurement(step["measured_um"], step["u_um"], "um")
    slope = response["slope_budget"]
    stage = [c for c in slope["components"] if c["name"].startswith("stage")]
    assert len(stage) == 2 and stage[1]["u"] == pytest.approx(1.5 / math.sqrt(3))
    assert response["fit"]["slope_u"] == slope["U"]
    assert any(w == gum.NOT_DECLARED for w in slope["warnings"])
    # the slope's U covers the stage: at least k·u_r·√Σw² with Σ(x − x̄)² = 9000 µm²
    assert slope["U"] >= 2 * (1.5 / math.sqrt(3)) / math.sqrt(9000.0)


def _repeat_u(steps):
    from inspection.analysis.run import sweep_response

    response = sweep_response(steps)
    judge.judge_sweep(response, steps, gum.calibration_uncertainty(None), "Z925")
    return next(c for c in response["steps"][1]["budget"]["components"]
                if c["name"] == "repeatability across frames, this step")


def test_sweep_repeatability_is_not_below_the_regions_own_frame_noise():
    # 16 regions, each with its own 6 µm frame noise, 2 frames: the regions' mean repeats to
    # 6/√(16·2) = 1.06 µm; its own scatter over 5 steps has 5 degrees of freedom and can come
    # out far lower, the regions' pooled scatter (80) cannot; the larger of the two is kept
    reps = [_repeat_u(_sweep_journal(noise_um=6.0, seed=seed)) for seed in range(8)]
    assert min(r["u"] for r in reps) > 0.9 and max(r["u"] for r in reps) < 1.6
    assert {r["dof"] for r in reps} == {5, 80}


def test_sweep_repeatability_keeps_a_frame_error_common_to_every_region():
    steps = _sweep_journal(noise_um=0.5, seed=3)
    rng = np.random.default_rng(7)
    for step in steps:  # every region of a frame moved by the same 4 µm-sigma error
        shift = rng.normal(0.0, 4.0, 2) / 1000.0
        for region in step["regions"]:
            region["frame_depths_mm"] = [d + s for d, s in zip(region["frame_depths_mm"], shift,
                                                               strict=True)]
            region["depth_mm"] = float(np.mean(region["frame_depths_mm"]))
    rep = _repeat_u(steps)
    # the regions' own noise alone would give 0.5/√32 = 0.09 µm; the common error shows in
    # the scatter of their mean (≈ 4/√2 µm) and that is what is kept, with its 5 degrees
    assert rep["u"] > 1.0 and rep["dof"] == 5


def test_fused_depth_is_checked_against_stereo():
    cal = gum.calibration_uncertainty(None)
    region = {"depth_mm": 240.0, "noise_um": 10.0, "n_eff": 1e4, "misfit_um": 0.0,
              "frame_depths_mm": [240.0], "stereo_depth_mm": 240.03, "stereo_share": 0.4}
    b = judge.depth_budget(region, cal)
    method = [c for c in b["components"] if c["name"].startswith("measurement method")][0]
    assert method["u"] == pytest.approx(0.030 / math.sqrt(3), rel=1e-6)
    alone = judge.depth_budget({**region, "stereo_share": 0.0, "stereo_depth_mm": None}, cal)
    assert alone["U"] is None and alone["text"].startswith("not measured (no stereo support")
    assert b["measured"] and not alone["measured"]
    assert any("without stereo support" in w for w in alone["warnings"])
