"""A step whose depth is not metric is marked in the journal and fails the verdict."""

from __future__ import annotations

import json

import numpy as np

from inspection.analysis.run import metric_depth_criterion
from inspection.plans import plan_for
from inspection.runner import execute
from tests.helpers.fake_rig import FakeCamera, FakeResult, FakeStage, fake_context


def _not_metric_on_step_3(frame, calibration, options):
    depth = (200.0 + frame.astype(np.float32) / 1000.0).astype(np.float32)
    result = FakeResult(depth=depth, stereo_depth=depth.copy())
    if float(np.median(depth)) > 212.5 + 0.08:  # step 3 (212.59 mm) and later
        result.depth_is_metric = False
        result.warnings = ["thin stereo support: 0.07 % of the view (42 px) has stereo depth, "
                           "below 2 % or 200 px: too little to scale the prior; the depth is "
                           "not metric"]
    return result


def test_a_step_that_is_not_metric_fails_the_verdict(tmp_path):
    stage = FakeStage()
    ctx = fake_context(tmp_path, stage, FakeCamera(stage))
    ctx.pipeline = _not_metric_on_step_3
    assert execute(ctx, plan_for(ctx.recipe)) == "completed"
    root = ctx.store.root
    steps = json.loads((root / "manifest.json").read_text())["steps"]
    assert [s.get("depth_is_metric", True) for s in steps] == [True, True, True, False, False]
    assert steps[3]["not_metric_frames"] == [0, 1]
    analysis = json.loads((root / "analysis.json").read_text())
    assert analysis["verdict"] == "FAIL"
    (criterion,) = [c for c in analysis["criteria"] if c["name"] == "metric_depth"]
    assert criterion["status"] == "FAIL" and criterion["measured"] == 2.0
    assert "step 3: thin stereo support" in criterion["note"]
    # the slope criterion alone would have passed
    assert [c["status"] for c in analysis["criteria"] if c["name"] == "slope"] == ["PASS"]


def test_no_criterion_when_every_step_is_metric():
    assert metric_depth_criterion([{"index": 0}, {"index": 1, "depth_is_metric": True}]) is None
