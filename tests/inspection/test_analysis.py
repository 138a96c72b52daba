"""Analysis on arrays: step response, card table, criteria (synthetic per-region depths)."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.analysis import (
    card_table,
    card_values,
    evaluate,
    match_planes,
    step_response,
    sweep_values,
)
from inspection.recipe import Criterion


def _sweep(rng, *, step_um=30.0, count=34, noise_um=1.0, regions=16, slope=1.0):
    commanded = 5000.0 + step_um * np.arange(count)
    tilt = rng.normal(0.0, 0.5, size=regions)  # fixed per-region offsets (a tilted target), mm
    depth = (212.5 + tilt[None, :] + slope * (commanded[:, None] - commanded[0]) / 1000.0
             + rng.normal(0.0, noise_um / 1000.0, size=(count, regions)))
    return commanded, depth


def test_step_response_on_a_clean_sweep(rng):
    commanded, depth = _sweep(rng)
    out = step_response(commanded, depth)
    fit = out["fit"]
    assert fit["slope"] == pytest.approx(1.0, abs=0.005)
    assert fit["slope_u"] < 0.005 and fit["r2"] > 0.9999
    assert fit["residual_rms_um"] < 0.6 and fit["max_deviation_um"] < 2.0
    assert out["all_resolved"] and out["resolved_count"] == 33
    assert out["smallest_resolved_step_um"] == pytest.approx(30.0)
    assert out["steps"][0]["resolved"] is None and out["steps"][0]["measured_um"] == 0.0
    assert out["steps"][-1]["commanded_um"] == pytest.approx(990.0)
    assert out["steps"][5]["measured_um"] == pytest.approx(150.0, abs=2.0)
    # the per-region offsets (up to mm) do not enter the spread: displacements are per region
    assert all(s["std_um"] < 3.0 for s in out["steps"][1:])
    assert out["repeatability_um"] is None
    assert [row["lag"] for row in out["resolution_by_lag"]] == [1, 2, 3]


def test_step_response_noise_hides_small_steps(rng):
    commanded, depth = _sweep(rng, step_um=1.0, noise_um=20.0)
    out = step_response(commanded, depth)
    assert not out["all_resolved"]
    assert out["resolved_fraction"] < 0.3
    lag3 = out["resolution_by_lag"][2]
    assert lag3["step_um"] == pytest.approx(3.0) and lag3["pairs"] == 31


def test_step_response_slope_and_wrong_direction(rng):
    commanded, depth = _sweep(rng, slope=0.9)
    assert step_response(commanded, depth)["fit"]["slope"] == pytest.approx(0.9, abs=0.005)
    commanded, depth = _sweep(rng, slope=-1.0)
    out = step_response(commanded, depth)
    assert out["resolved_count"] == 0  # moving against the commanded direction is not resolved


def test_repeatability_from_frames(rng):
    commanded, depth = _sweep(rng, count=5)
    frames = depth.mean(axis=1)[:, None] + rng.normal(0, 0.002, size=(5, 4))
    out = step_response(commanded, depth, frame_depth_mm=frames)
    assert out["repeatability_um"] == pytest.approx(2.0, rel=0.5)
    assert out["frames_per_step"] == 4
    assert out["steps"][1]["u_um"] > 2 * out["steps"][1]["std_um"] / 4


def test_step_response_validates_shapes():
    with pytest.raises(ValueError, match=r"\(N,\)"):
        step_response(np.zeros(3), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="at least 2 steps and 2 regions"):
        step_response(np.zeros(3), np.zeros((3, 1)))


def test_nan_regions_are_ignored(rng):
    commanded, depth = _sweep(rng, count=6)
    depth[2, :3] = np.nan
    out = step_response(commanded, depth)
    assert out["steps"][2]["n_regions"] == 13 and out["resolved_count"] == 5


def test_match_planes_one_to_one():
    assert match_planes([220, 230, 240], [241.0, 219.5, 300.0, 229.0]) == [1, 3, 0]
    assert match_planes([220, 230], [221.0]) == [0, None]
    assert match_planes([220], [260.0]) == [None]


def test_card_table_and_values():
    rows = card_table([
        {"label": "8", "nominal_mm": 220.0, "measured_mm": 220.11, "sem_mm": 0.01,
         "repeat_mm": 0.0, "flatness_um": 40.0, "truth_mm": 220.0},
        {"label": "9", "nominal_mm": 230.0, "measured_mm": 233.0, "sem_mm": 0.01,
         "flatness_um": 80.0},
        {"label": "10", "nominal_mm": 240.0, "measured_mm": None},
    ], tolerance_pct=1.0)
    assert rows[0]["status"] == "PASS" and rows[0]["error_mm"] == pytest.approx(0.11)
    assert rows[0]["error_pct"] == pytest.approx(0.05) and rows[0]["u_mm"] == pytest.approx(0.02)
    assert rows[0]["truth_error_pct"] == pytest.approx(0.05)
    assert rows[1]["status"] == "FAIL" and rows[1]["error_pct"] == pytest.approx(1.3043, 1e-3)
    assert rows[2]["status"] == "FAIL" and "no plane" in rows[2]["note"]
    values = card_values(rows)
    assert values["max_error_pct"] == (None, None) and values["cards_found"][0] == 2.0
    values = card_values(rows[:2])
    assert values["max_error_pct"][0] == pytest.approx(1.3043, 1e-3)
    assert values["max_flatness_um"][0] == 80.0


def test_evaluate_each_comparison():
    criteria = [Criterion("slope", "within", (0.98, 1.02), "1", "slope"),
                Criterion("residual_rms_um", "<=", 3.0, "um", "rms"),
                Criterion("resolved_fraction", ">=", 1.0, "1", "resolved"),
                Criterion("repeatability_um", "<=", 1.0, "um", "repeat")]
    rows, verdict = evaluate(criteria, {"slope": (1.003, 0.004), "residual_rms_um": (3.5, None),
                                        "resolved_fraction": (1.0, None)})
    assert [r["status"] for r in rows] == ["PASS", "FAIL", "PASS", "FAIL"]
    assert rows[0]["margin"] == pytest.approx(0.017) and rows[0]["uncertainty"] == 0.004
    assert rows[1]["margin"] == pytest.approx(-0.5) and rows[3]["note"] == "not measured"
    assert rows[0]["limit"] == [0.98, 1.02]
    assert verdict == "FAIL"
    assert evaluate(criteria[:1], {"slope": (1.0, None)})[1] == "PASS"


def test_sweep_values_names_match_the_recipe_criteria(rng):
    from inspection.recipe import CRITERIA

    commanded, depth = _sweep(rng, count=4)
    assert set(sweep_values(step_response(commanded, depth))) == set(CRITERIA["stage_sweep"])


def test_paired_test_sees_small_steps_under_fixed_region_offsets(rng):
    # each region keeps its own slowly drifting bias: the spread across regions is large, the
    # change of each region between two steps is not
    commanded = 10.0 * np.arange(12)
    drift = np.cumsum(rng.normal(0.0, 0.004, size=(12, 16)), axis=0)
    depth = 212.5 + commanded[:, None] / 1000.0 + drift + rng.normal(0, 0.001, (12, 16))
    welch = step_response(commanded, depth)
    paired = step_response(commanded, depth, test="paired")
    assert paired["resolved_count"] > welch["resolved_count"]
    assert paired["test_name"] == "paired" and "paired" in paired["test"]
    assert welch["steps"][3]["p_paired"] == paired["steps"][3]["p_value"]
    assert welch["resolution_by_lag"][0]["paired_resolved"] == paired["resolved_count"]
    with pytest.raises(ValueError, match="test must be one of"):
        step_response(commanded, depth, test="z")
