"""``ocfn run`` end to end: dry run, a malformed recipe's full error list, and a sweep killed
mid-run (SIGINT, then SIGKILL) and resumed to the same results as an uninterrupted one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from inspection.cli import main
from tests.helpers.files import ROOT
from tests.helpers.recipes import mini_sweep

MINI = mini_sweep(rig={"stage": {"url": "sim://?time_scale=20"}})


def test_dry_run_of_the_bundled_sweep(capsys):
    assert main(["run", "--dry-run", str(ROOT / "recipes" / "resolution-30um.toml")]) == 0
    out = capsys.readouterr().out
    assert "steps: 34, moves: 34, captures: 68" in out  # two frames per position
    assert "stage positions: 0.0000 .. 0.9900 mm" in out and "dry run: OK" in out


def test_dry_run_finds_travel_problems(tmp_path, capsys):
    recipe = tmp_path / "far.toml"
    recipe.write_text(MINI.replace("start_mm = 0.0", "start_mm = 24.95"))
    assert main(["run", "--dry-run", str(recipe)]) == 1
    out = capsys.readouterr().out
    assert "step 2: move to 25.0100 mm is outside the stage travel 0 .. 25 mm" in out


def test_an_out_that_is_a_file_is_found_by_the_dry_run_and_refused_by_the_run(tmp_path,
                                                                              capsys):
    recipe = tmp_path / "mini.toml"
    recipe.write_text(MINI)
    taken = tmp_path / "notes.txt"
    taken.write_text("not a folder")
    assert main(["run", "--dry-run", str(recipe), "--out", str(taken / "runs")]) == 1
    out = capsys.readouterr().out
    assert f"problem: --out {taken / 'runs'}: {taken} is a file, not a folder" in out
    assert out.rstrip().endswith("dry run: 1 problem(s)")
    assert main(["run", str(recipe), "--out", str(taken), "--no-report"]) == 2
    assert (capsys.readouterr().err.strip() == f"ocfn run: error: cannot create the output folder "
            f"{taken}: {taken} is a file, not a folder")
    assert taken.read_text() == "not a folder"


def test_malformed_recipe_lists_every_problem(tmp_path, capsys):
    recipe = tmp_path / "bad.toml"
    recipe.write_text(MINI.replace("count = 3", "count = 0").replace("step_um = 30.0",
                                                                     "step_um = -3")
                      .replace('type = "virtual"', 'type = "virtual"\ncolour = 1')
                      .replace("[sweep]", "[acceptance]\nslope = { max = 1, unit = \"mm\" }\n"
                                          "[sweep]"))
    assert main(["run", str(recipe), "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert "5 problems" in err  # the camera's unknown key is found while parsing, too
    for key in ("sweep.count", "sweep.step_um", "acceptance.slope.unit", "rig.camera.colour"):
        assert f"bad.toml: {key}: " in err
    assert not (tmp_path / "runs").exists()


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "inspection", "run", *args, "--no-report"],
                            cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_steps(runs: Path, count: int, proc: subprocess.Popen, timeout: float = 120):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for manifest in runs.glob("*/manifest.json"):
            try:
                if len(json.loads(manifest.read_text())["steps"]) >= count:
                    return manifest.parent
            except (json.JSONDecodeError, OSError):
                pass  # never: the manifest is replaced atomically; kept for safety
        if proc.poll() is not None:
            raise AssertionError(f"run ended early: {proc.communicate()}")
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("no step completed in time")


@pytest.mark.slow
def test_killed_sweeps_resume_to_the_same_results(tmp_path):
    recipe = tmp_path / "mini.toml"
    recipe.write_text(MINI)
    env_cwd = ROOT
    # the reference: one uninterrupted run
    ref = subprocess.run([sys.executable, "-m", "inspection", "run", str(recipe), "--no-report",
                          "--out", str(tmp_path / "ref")], cwd=env_cwd, capture_output=True,
                         text=True, timeout=300)
    assert ref.returncode in (0, 1), ref.stderr
    (ref_dir,) = (tmp_path / "ref").iterdir()

    # SIGINT after the first step: interrupted, the stage stopped, exit status 130
    runs = tmp_path / "runs"
    proc = _start([str(recipe), "--out", str(runs)], env_cwd)
    run_dir = _wait_for_steps(runs, 1, proc)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and "Ctrl-C" in manifest["error"]
    done = len(manifest["steps"])
    assert 1 <= done < 3 and f"--resume {run_dir}" in err

    # resume, then SIGKILL it as soon as one more step is on disk: nothing can clean up
    proc = _start(["--resume", str(run_dir)], env_cwd)
    _wait_for_steps(runs, done + 1, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["status"] == "running" and len(manifest["steps"]) >= done + 1
    assert not list(run_dir.rglob("*.tmp*"))  # nothing half-written is left under a real name

    final = subprocess.run([sys.executable, "-m", "inspection", "run", "--resume", str(run_dir),
                            "--no-report"], cwd=env_cwd, capture_output=True, text=True,
                           timeout=300)
    assert final.returncode in (0, 1), final.stderr
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["status"] == "completed" and len(manifest["resumed_utc"]) == 2
    a = pd.read_csv(ref_dir / "results.csv")
    b = pd.read_csv(run_dir / "results.csv")
    pd.testing.assert_frame_equal(a.drop(columns=["stage_position_mm"]),
                                  b.drop(columns=["stage_position_mm"]))
    fa = json.loads((ref_dir / "analysis.json").read_text())["step_response"]["fit"]
    fb = json.loads((run_dir / "analysis.json").read_text())["step_response"]["fit"]
    assert fa == fb


@pytest.mark.slow
def test_card_depth_recipe_end_to_end(tmp_path, capsys):
    status = main(["run", str(ROOT / "recipes" / "card-depth.toml"), "--no-report", "--out",
                   str(tmp_path)])
    out = capsys.readouterr().out
    assert status == 0, out
    (run_dir,) = tmp_path.iterdir()
    analysis = json.loads((run_dir / "analysis.json").read_text())
    cards = analysis["cards"]
    assert [c["label"] for c in cards] == ["8", "9", "10", "J", "Q", "K"]
    assert all(c["status"] == "PASS" for c in cards)  # within the paper's 1 %
    assert max(abs(c["truth_error_pct"]) for c in cards) < 0.5
    for card in cards:
        assert (run_dir / card["mask"]).is_file()
    table = pd.read_csv(run_dir / "results.csv")
    assert set(table["region"]) == {f"card-{c['label']}" for c in cards}
