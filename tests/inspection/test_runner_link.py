"""The journal records what the stage link cost each step: sends, resends, resynchronisations."""

from __future__ import annotations

import json
import logging

import pytest

from inspection.plans import Checkpoint, Home, Move
from inspection.runner import RunContext, Runner
from inspection.store import RunStore
from stage.kdc101 import open_stage

TARGETS = [1.0, 1.03, 4.0, 4.03, 0.5, 0.53]


def _journal(tmp_path, url):
    """Home, then move and checkpoint each target on the stage ``url`` names; the steps."""
    store = RunStore.create(tmp_path / "runs", name="link-sweep", kind="stage_sweep",
                            recipe_text="", calibration={}, stage={}, camera={"type": "none"})
    with open_stage(url, reply_timeout_s=0.1, margin_s=0.3) as stage:
        # Move and Checkpoint alone use neither the recipe nor a camera
        ctx = RunContext(recipe=None, store=store, camera=None, calibration=None,
                         options=None, stage=stage, log=lambda s: None)
        plan = [Home()]
        for i, mm in enumerate(TARGETS):
            plan += [Move(step=i, position_mm=mm), Checkpoint(step=i, commanded_mm=mm)]
        Runner(ctx).run(iter(plan))
        total = stage.link_stats
    steps = json.loads((store.root / "manifest.json").read_text())["steps"]
    return steps, total


def test_a_clean_link_journals_no_resends(tmp_path):
    steps, total = _journal(tmp_path, "sim://?time_scale=50")
    assert len(steps) == len(TARGETS)
    for step in steps:
        link = step["link"]
        assert set(link) == {"sends", "resends", "resyncs", "garbled_bytes"}
        assert link["sends"] > 0  # at least the move command and the polls
        assert link["resends"] == link["resyncs"] == link["garbled_bytes"] == 0
    assert total.resends == 0


def test_a_lossy_link_journals_its_resends_and_logs_them(tmp_path, caplog):
    caplog.set_level(logging.INFO)
    url = "sim://?time_scale=50&fault_rate=0.08&faults=corrupt,drop&seed=4"
    steps, total = _journal(tmp_path, url)
    for step, mm in zip(steps, TARGETS, strict=True):
        assert step["measured_mm"] == pytest.approx(mm, abs=0.5e-3)
    journal = {key: sum(s["link"][key] for s in steps) for key in steps[0]["link"]}
    assert journal["resends"] > 0 and journal["resyncs"] > 0 and journal["garbled_bytes"] > 0
    assert journal["resends"] <= total.resends  # homing, before step 0, may have resent too
    assert journal["sends"] < total.sends
    resent = [r for r in caplog.records if "resending" in r.getMessage()]
    assert len(resent) == total.resends  # every resend is logged, once
    assert all(r.levelno == logging.INFO and r.name == "stage.connection" for r in resent)
    skipped = [r for r in caplog.records if "to resynchronise" in r.getMessage()]
    assert skipped and sum(int(r.args[1]) for r in skipped) == total.garbled_bytes
    done = [r for r in caplog.records if r.name == "inspection.runner"]
    assert len(done) == len(TARGETS) and "resends" in done[0].getMessage()
