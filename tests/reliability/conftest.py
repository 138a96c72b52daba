"""Fixtures of the reliability tests: a small sweep recipe, a finished and an interrupted run.

Every test here asserts the message the user sees and that no file was lost or half-written
(``tests.helpers.files``: ``no_traceback``, ``hashes``).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.helpers.recipes import mini_sweep


@pytest.fixture(scope="session")
def mini_recipe(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("recipe") / "mini.toml"
    path.write_text(mini_sweep(), encoding="utf-8")
    return path


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory, mini_recipe) -> Path:
    """A completed 3-step sweep on the virtual rig and simulated stage (no report)."""
    from inspection.cli import main

    out = tmp_path_factory.mktemp("runs")
    status = main(["run", str(mini_recipe), "--no-report", "--out", str(out)])
    assert status in (0, 1)
    (run_dir,) = out.iterdir()
    return run_dir


@pytest.fixture
def interrupted_run(finished_run, tmp_path) -> Path:
    """A copy of the finished run made to look interrupted after 2 of its 3 steps."""
    import json

    run_dir = tmp_path / finished_run.name
    shutil.copytree(finished_run, run_dir)
    manifest = json.loads((run_dir / "manifest.json").read_text())
    last = manifest["steps"].pop()
    for key in ("depth", "stereo_depth", "summary", "truth"):
        if last.get(key):
            (run_dir / last[key]).unlink(missing_ok=True)
    for frame in last["frames"]:
        (run_dir / frame).unlink(missing_ok=True)
    manifest["status"] = "interrupted"
    manifest["error"] = "interrupted (Ctrl-C) after 2 completed step(s)"
    (run_dir / "manifest.json").write_text(json.dumps(manifest, indent=2))
    for name in ("analysis.json", "results.csv", "results.parquet"):
        (run_dir / name).unlink(missing_ok=True)
    return run_dir
