"""The runner on fake hardware: the handler table, the run folder, interruption and resume."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from inspection.errors import CameraError, RunError
from inspection.plans import Message, plan_for
from inspection.runner import Runner, execute
from inspection.store import RunStore
from tests.helpers.fake_rig import FakeCamera, FakeStage, fake_context


def _run(tmp_path, **kw):
    stage = FakeStage()
    ctx = fake_context(tmp_path, stage, FakeCamera(stage, **kw))
    return ctx, execute(ctx, plan_for(ctx.recipe))


def test_a_sweep_fills_the_run_folder(tmp_path):
    ctx, status = _run(tmp_path)
    root = ctx.store.root
    assert status == "completed"
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["status"] == "completed" and len(manifest["steps"]) == 5
    step = manifest["steps"][2]
    assert step["frames"] == ["frames/step0002_f00.png", "frames/step0002_f01.png"]
    for key in ("depth", "stereo_depth", "summary"):
        assert (root / step[key]).is_file()
    assert step["commanded_mm"] == pytest.approx(5.06)
    table = pd.read_csv(root / "results.csv")
    assert len(table) == 5 * 6
    for column in ("step", "region", "commanded_um", "stage_position_mm", "depth_mm",
                   "tilt_x_deg", "tilt_y_deg", "rms_um", "ptv_um", "n_px"):
        assert column in table.columns
    analysis = json.loads((root / "analysis.json").read_text())
    response = analysis["step_response"]
    assert response["fit"]["slope"] == pytest.approx(1.0, abs=0.01)
    assert response["all_resolved"] and response["repeatability_um"] is not None
    assert analysis["verdict"] == "PASS" and analysis["criteria"][0]["status"] == "PASS"
    assert len(analysis["planes"]) == 6
    # the virtual rig's ground truth travels with every step
    assert (root / "truth/step0004.tiff").is_file()
    assert table["truth_depth_mm"].iloc[-1] == pytest.approx(212.62, abs=1e-4)
    assert response["steps"][4]["truth_um"] == pytest.approx(120.0, abs=0.02)  # float32 maps
    assert abs(response["steps"][4]["error_um"]) < 3.0
    comparison = analysis["truth_comparison"]["fused"]
    assert comparison["coverage"] == 1.0 and comparison["rmse_mm"] < 0.005
    assert not (root / "run.lock").exists()


def test_interrupt_then_resume_gives_the_same_results(tmp_path):
    reference, _ = _run(tmp_path / "a")
    stage = FakeStage()
    ctx = fake_context(tmp_path / "b", stage, FakeCamera(stage, interrupt_on=6))  # step 2, frame 1
    with pytest.raises(KeyboardInterrupt):
        execute(ctx, plan_for(ctx.recipe))
    store = RunStore.open(ctx.store.root)
    assert store.status == "interrupted" and store.completed_steps == {0, 1}
    assert stage.stopped == 1 and "Ctrl-C" in store.manifest["error"]
    partial = json.loads((store.root / "analysis.json").read_text())  # what was measured
    assert partial["verdict"] == "INCOMPLETE" and partial["steps_completed"] == 2
    store.mark_resumed()
    stage2 = FakeStage()
    camera2 = FakeCamera(stage2)
    resumed = fake_context(tmp_path / "b", stage2, camera2, store=store)
    assert execute(resumed, plan_for(resumed.recipe)) == "completed"
    assert camera2.count == 3 * 2  # only steps 2..4 captured again
    a = pd.read_csv(reference.store.root / "results.csv")
    b = pd.read_csv(store.root / "results.csv")
    pd.testing.assert_frame_equal(a, b)
    ja = json.loads((reference.store.root / "analysis.json").read_text())
    jb = json.loads((store.root / "analysis.json").read_text())
    assert ja["step_response"]["fit"] == jb["step_response"]["fit"]


def test_hardware_error_marks_the_run_interrupted(tmp_path):
    stage = FakeStage(fail_at_mm=5.06)
    ctx = fake_context(tmp_path, stage, FakeCamera(stage))
    with pytest.raises(RunError, match="hardware error after 2 completed step"):
        execute(ctx, plan_for(ctx.recipe))
    store = RunStore.open(ctx.store.root)
    assert store.status == "interrupted" and "servo fault" in store.manifest["error"]
    assert stage.stopped == 1


def test_camera_error_is_a_hardware_error(tmp_path):
    class Broken(FakeCamera):
        def capture(self, seed=0, pose=None):
            raise CameraError("no frame from the sensor")

    stage = FakeStage()
    ctx = fake_context(tmp_path, stage, Broken(stage))
    with pytest.raises(RunError, match="no frame from the sensor"):
        execute(ctx, plan_for(ctx.recipe))
    assert RunStore.open(ctx.store.root).status == "interrupted"


def test_unknown_message_is_a_named_error(tmp_path):
    class Dance(Message):
        pass

    stage = FakeStage()
    ctx = fake_context(tmp_path, stage, FakeCamera(stage))
    with pytest.raises(RunError, match="no handler for plan message Dance"):
        Runner(ctx).run(iter([Dance()]))


def test_any_other_error_marks_the_run_failed(tmp_path):
    stage = FakeStage()
    ctx = fake_context(tmp_path, stage, FakeCamera(stage))
    ctx.pipeline = lambda *a: (_ for _ in ()).throw(ZeroDivisionError("bug"))
    with pytest.raises(ZeroDivisionError):
        execute(ctx, plan_for(ctx.recipe))
    store = RunStore.open(ctx.store.root)
    assert store.status == "failed" and "ZeroDivisionError" in store.manifest["error"]
