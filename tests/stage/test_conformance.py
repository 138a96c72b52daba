"""Conformance to the ``Stage`` protocol of docs/contracts.md §2, through ``open_stage``."""

from __future__ import annotations

import pytest

from stage import DeviceInfo, LimitError, Stage, StageError, StageStatus, open_stage


def check_stage(stage: Stage) -> None:
    """What the runner and the virtual rig rely on, for any ``Stage``."""
    assert isinstance(stage, Stage)
    lo, hi = stage.travel_mm
    assert lo < hi
    info = stage.identify()
    assert isinstance(info, DeviceInfo)
    assert info.model and info.serial and info.firmware and info.actuator
    assert info.travel_mm == stage.travel_mm
    stage.home()
    assert stage.position() == pytest.approx(lo, abs=1e-3)
    for target in (lo + 1.0, lo + 1.03, lo + 1.06):
        got = stage.move_absolute(target)
        assert isinstance(got, float)
        assert got == pytest.approx(target, abs=0.5e-3)
        assert stage.position() == pytest.approx(got, abs=0.5e-3)
    assert stage.move_relative(-0.06) == pytest.approx(lo + 1.0, abs=0.5e-3)
    st = stage.status()
    assert isinstance(st, StageStatus)
    assert st.homed and not st.moving and st.position_mm == pytest.approx(lo + 1.0, abs=1e-3)
    stage.stop(immediate=True)
    stage.stop(immediate=False)
    with pytest.raises(LimitError):
        stage.move_absolute(hi + 0.1)
    with pytest.raises(LimitError):
        stage.move_relative(-(hi - lo) - 1.0)
    # refused before anything is sent: the stage stays where it was
    assert stage.position() == pytest.approx(lo + 1.0, abs=1e-3) and not stage.status().moving


@pytest.mark.parametrize("url", ["sim://?time_scale=50", "spy://sim://?time_scale=50&seed=3",
                                 "sim://?time_scale=50&actuator=Z912&noise_um=0.05"])
def test_kdc101_on_the_simulator_conforms(url, capsys):
    actuator = "Z912" if "Z912" in url else "Z925"
    with open_stage(url, actuator=actuator) as stage:
        check_stage(stage)
        assert stage.identify().actuator == actuator
    if url.startswith("spy://"):
        assert "TX 53 04 06 00 d0 01" in capsys.readouterr().err  # MOT_MOVE_ABSOLUTE, in hex


def test_open_stage_rejects_bad_urls():
    with pytest.raises(StageError, match="unknown stage URL scheme 'tcp'"):
        open_stage("tcp://somewhere")
    with pytest.raises(StageError, match="non-empty"):
        open_stage("")
    with pytest.raises(StageError, match="unknown actuator"):
        open_stage("sim://", actuator="Z1")
    with pytest.raises(StageError, match="needs a device path"):
        open_stage("serial://")


def test_close_is_idempotent_and_later_calls_fail():
    stage = open_stage("sim://?time_scale=50")
    stage.close()
    stage.close()
    with pytest.raises(StageError):
        stage.position()
