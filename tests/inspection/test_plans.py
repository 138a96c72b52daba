"""Plans are pure generators of frozen messages; the dry run checks them without hardware."""

from __future__ import annotations

import dataclasses

import pytest

from inspection.plans import (
    Analyse,
    Capture,
    Checkpoint,
    Home,
    Move,
    Settle,
    Summarise,
    dry_run,
    frame_seed,
    plan_for,
    sweep_plan,
)
from inspection.recipe import CaptureSpec, SweepSpec, parse_recipe
from tests.helpers.recipes import make_recipe

SWEEP = make_recipe(sweep={"settle_s": 0.1})


def test_sweep_plan_messages_in_order():
    sweep = SweepSpec(start_mm=5.0, step_um=30.0, count=3, settle_s=0.5, frames_per_step=2)
    plan = list(sweep_plan(sweep, seed=7))
    kinds = [type(m).__name__ for m in plan]
    assert kinds[0] == "Home" and kinds[-1] == "Summarise"
    assert kinds[1:8] == ["Move", "Settle", "Capture", "Capture", "Analyse", "Checkpoint",
                          "Move"]
    moves = [m.position_mm for m in plan if isinstance(m, Move)]
    assert moves == pytest.approx([5.0, 5.03, 5.06])
    captures = [m for m in plan if isinstance(m, Capture)]
    assert [(m.step, m.frame) for m in captures] == [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0),
                                                     (2, 1)]
    assert len({m.seed for m in captures}) == 6
    assert all(m.step is None for m in plan if isinstance(m, Home | Summarise))


def test_messages_are_frozen_and_plans_repeatable():
    sweep = SweepSpec(start_mm=1.0, step_um=10.0, count=2)
    first, second = list(sweep_plan(sweep, seed=1)), list(sweep_plan(sweep, seed=1))
    assert first == second
    with pytest.raises(dataclasses.FrozenInstanceError):
        first[1].position_mm = 3.0


def test_frame_seed_is_deterministic_and_distinct():
    assert frame_seed(1, 2, 3) == frame_seed(1, 2, 3)
    assert len({frame_seed(1, s, f) for s in range(10) for f in range(3)}) == 30
    assert frame_seed(1, 0, 0) != frame_seed(2, 0, 0)


def test_plan_for_kinds():
    recipe = parse_recipe(SWEEP, source="r.toml")
    plan = list(plan_for(recipe))
    assert sum(isinstance(m, Checkpoint) for m in plan) == 4
    assert sum(isinstance(m, Settle) for m in plan) == 4
    cards = parse_recipe("""
name = "c"
kind = "card_depth"
[rig.camera]
type = "virtual"
scene = "cards"
[cards]
nominal_mm = { "8" = 220.0 }
frames = 2
""", source="c.toml")
    kinds = [type(m) for m in plan_for(cards)]
    assert kinds == [Capture, Capture, Analyse, Checkpoint, Summarise]


def test_dry_run_reports_every_problem():
    sweep = SweepSpec(start_mm=24.9, step_um=50.0, count=5)
    report = dry_run(sweep_plan(sweep), travel_mm=(0.0, 25.0), frame_size=(3072, 1300),
                     calibration_size=(3000, 1300), bytes_per_frame=8_000_000,
                     bytes_per_step=17_000_000, disk_free_bytes=50_000_000)
    assert report.steps == 5 and report.moves == 5 and report.captures == 5
    travel = [p for p in report.problems if "outside the stage travel" in p]
    assert len(travel) == 2 and "step 3" in travel[0] and "25.0500 mm" in travel[0]
    assert any("3072x1300" in p and "3000x1300" in p for p in report.problems)
    assert any("only 50 MB" in p for p in report.problems)
    assert not report.ok and "dry run: 4 problem(s)" in report.lines()[-1]


def test_dry_run_ok():
    report = dry_run(sweep_plan(SweepSpec(start_mm=5.0, step_um=30.0, count=34)),
                     travel_mm=(0.0, 25.0), frame_size=(3072, 1300),
                     calibration_size=(3072, 1300), bytes_per_frame=8_000_000,
                     bytes_per_step=17_000_000, disk_free_bytes=10**12)
    assert report.ok and report.travel_span_mm == pytest.approx((5.0, 5.99))
    assert report.disk_needed_bytes == 34 * 25_000_000
    assert report.lines()[-1] == "dry run: OK"


def test_calibration_plan_has_a_step_per_pose():
    from inspection.plans import calibration_plan

    plan = list(calibration_plan(CaptureSpec(poses=3)))
    assert [m.pose for m in plan if isinstance(m, Capture)] == [0, 1, 2]
    assert not any(isinstance(m, Move | Analyse) for m in plan)
