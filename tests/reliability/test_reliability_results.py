"""Items 3-8: a resumed, concurrent, interrupted or failing run never corrupts its results."""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from inspection.cli import main
from tests.helpers.files import ROOT, hashes, no_traceback, run_ocfn
from tests.helpers.stage import serve_sim


def _resume(run_dir: Path, *extra) -> int:
    return main(["run", "--resume", str(run_dir), "--no-report", *extra])


def test_item03_resume_refuses_a_changed_calibration(interrupted_run, capsys):
    path = interrupted_run / "calibration.json"
    calibration = json.loads(path.read_text())
    calibration["T"][0] = -4.4
    path.write_text(json.dumps(calibration, indent=2))
    before = hashes(interrupted_run)
    assert _resume(interrupted_run) == 2
    err = capsys.readouterr().err
    no_traceback(err)
    assert "calibration.json: changed since the run started (sha256 differs" in err
    assert hashes(interrupted_run) == before  # nothing measured with the edited calibration
    assert json.loads((interrupted_run / "manifest.json").read_text())["status"] == "interrupted"


@pytest.mark.parametrize("victim", ["frames/step0001_f00.png", "depth/step0000_stereo.tiff"])
def test_item04_resume_refuses_missing_journalled_files(interrupted_run, capsys, victim):
    (interrupted_run / victim).unlink()
    before = hashes(interrupted_run)
    assert _resume(interrupted_run) == 2
    err = capsys.readouterr().err
    no_traceback(err)
    assert f"{victim} missing" in err and "--redo-missing" in err
    assert hashes(interrupted_run) == before
    assert not (interrupted_run / "analysis.json").exists()  # no verdict on lost data


def test_item04_changed_file_is_redone_with_the_option(interrupted_run, capsys):
    victim = interrupted_run / "frames/step0001_f00.png"
    victim.write_bytes(victim.read_bytes()[:-10])  # truncated by hand
    assert _resume(interrupted_run) == 2
    assert "frames/step0001_f00.png changed" in capsys.readouterr().err
    assert _resume(interrupted_run, "--redo-missing") in (0, 1)
    err = capsys.readouterr().err
    assert "redoing step(s) 1" in err
    manifest = json.loads((interrupted_run / "manifest.json").read_text())
    assert manifest["status"] == "completed"
    assert [s["index"] for s in manifest["steps"]] == [0, 1, 2]
    after = hashes(interrupted_run)
    for entry in manifest["steps"]:  # every journalled file is there with its hash
        for name, digest in entry["sha256"].items():
            assert after[name] == digest


def test_item05_a_locked_run_folder_is_refused(interrupted_run, capsys):
    # another process has taken the folder's lock (and not yet written its PID)
    fd = os.open(interrupted_run / "run.lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    try:
        before = hashes(interrupted_run)
        assert _resume(interrupted_run) == 2
        err = capsys.readouterr().err
        no_traceback(err)
        assert "another process" in err and "run.lock is held" in err
        assert hashes(interrupted_run) == before
    finally:
        os.close(fd)


@pytest.fixture
def sim_server(tmp_path):
    link = tmp_path / "stage"
    with serve_sim(link, "--time-scale", "20") as proc:
        yield link, proc


def test_item06_the_stage_port_is_exclusive(sim_server):
    from stage import open_stage

    link, _ = sim_server
    with open_stage(str(link), speedup=20) as stage:
        stage.home()
        second = run_ocfn("stage", "move", "--port", link, "1.0")
        assert second.returncode == 5, second.stderr
        no_traceback(second.stderr)
        assert "is in use by another process" in second.stderr
        assert abs(stage.move_absolute(2.0) - 2.0) < 1e-3  # the first client's move is whole
    # once the first client is gone, the port is free again
    assert run_ocfn("stage", "position", "--port", link).returncode == 0


def test_item06_serve_sim_refuses_a_live_link(sim_server):
    link, first = sim_server
    target = os.readlink(link)
    second = run_ocfn("stage", "serve-sim", "--link", link, timeout=20)
    assert second.returncode == 2
    no_traceback(second.stderr)
    assert "points at the live terminal" in second.stderr
    assert os.readlink(link) == target and first.poll() is None  # the first one still serves
    assert run_ocfn("stage", "position", "--port", link).returncode == 0


def test_item07_a_failed_report_leaves_the_run_folder_as_it_was(tmp_path, capsys, monkeypatch):
    from tests.helpers import runfolder

    monkeypatch.setenv("OCFN_REPORT_3D", "0")
    run = runfolder.make_sweep_run(tmp_path, n_steps=4)
    (run / "depth" / "step0000_stereo.tiff").unlink()
    before = hashes(run)
    status = main(["report", str(run)])
    assert status == 2
    no_traceback(capsys.readouterr().err)
    assert hashes(run) == before  # no figures, no clouds, no staging folder, no PDF
    assert sorted(p.name for p in run.iterdir() if p.name.startswith(".")) == []


SIGNAL_SCRIPT = """
import os, signal, sys, time
import inspection.run_cli as run_cli
def early(*args, **kwargs):  # the signal arrives just after the run folder is announced
    os.kill(os.getpid(), getattr(signal, sys.argv[1]))
    time.sleep(5)
run_cli._execute = early
from inspection.cli import main
sys.exit(main(["run", sys.argv[2], "--no-report", "--out", sys.argv[3]]))
"""


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGINT"])
def test_item08_a_signal_at_the_start_marks_the_run_interrupted(tmp_path, mini_recipe, signame):
    out = tmp_path / "runs"
    proc = subprocess.run([sys.executable, "-c", SIGNAL_SCRIPT, signame, str(mini_recipe),
                           str(out)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 130, proc.stderr
    (run_dir,) = out.iterdir()
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["status"] == "interrupted"
    assert f"ocfn run --resume {run_dir}" in proc.stderr
    assert not (run_dir / "run.lock").exists()
    assert set(hashes(run_dir)) == {"recipe.toml", "calibration.json", "manifest.json"}
    time.sleep(0)  # (nothing else ran)
