"""Items 1 and 2: ``--overwrite`` and ``--out`` never destroy an input or a run folder's files."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import cv2
import pytest

from inspection.cli import main
from tests.helpers.files import hashes, no_traceback
from tests.helpers.stereo_scene import calibration, make_scene, raw_frame


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """A user's folder: a raw frame, its calibration and a notes file."""
    from ocfn.calibration import save_calibration

    left, right, _ = make_scene()
    folder = tmp_path_factory.mktemp("user")
    cal = calibration()
    save_calibration(cal, folder / "calibration.json")
    cv2.imwrite(str(folder / "frame.png"), raw_frame(left, right, cal))
    (folder / "notes.txt").write_text("my notes\n")
    return folder


def _depth(folder: Path, out, *extra) -> int:
    return main(["depth", str(folder / "frame.png"), "--calib", str(folder / "calibration.json"),
                 "--out", str(out), "--no-refine", *extra])


@pytest.mark.parametrize("target", ["folder", "frame", "cwd"])
def test_item01_overwrite_never_replaces_inputs_or_the_working_directory(
        inputs, tmp_path, capsys, monkeypatch, target):
    user = tmp_path / "user"
    user.mkdir()
    for p in inputs.iterdir():
        (user / p.name).write_bytes(p.read_bytes())
    before = hashes(user)
    monkeypatch.chdir(user if target == "cwd" else tmp_path)
    out = {"folder": user, "frame": user / "frame.png", "cwd": Path(".")}[target]
    assert _depth(user, out, "--overwrite") == 2
    err = capsys.readouterr().err
    no_traceback(err)
    expected = {"folder": "holds the input", "frame": "is a file, not a folder",
                "cwd": "is the working directory"}[target]
    assert expected in err and err.startswith("ocfn depth: error: --out ")
    assert hashes(user) == before  # the frame, the calibration and the notes are all there
    assert sorted(p.name for p in tmp_path.iterdir()) == ["user"]  # no '.old-*' left behind


def test_item01_overwrite_replaces_only_a_folder_ocfn_depth_wrote(inputs, tmp_path, capsys):
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "summary.json").write_text("{}")
    (notes / "todo.txt").write_text("keep me")
    before = hashes(notes)
    assert _depth(inputs, notes, "--overwrite") == 2
    err = capsys.readouterr().err
    assert "not written by 'ocfn depth' (it holds todo.txt)" in err
    assert hashes(notes) == before
    ours = tmp_path / "ours"
    assert _depth(inputs, ours) == 0
    first = hashes(ours)
    assert _depth(inputs, ours, "--overwrite") == 0  # ocfn depth's own folder: replaced
    assert set(hashes(ours)) == set(first)


def test_item13_depth_output_folder_has_ordinary_permissions(inputs, tmp_path):
    out = tmp_path / "out"
    old = os.umask(0o022)
    try:
        assert _depth(inputs, out) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o755  # not mkdtemp's 0700


def test_item02_report_out_never_overwrites_the_run_folders_files(tmp_path, capsys):
    from tests.helpers import runfolder

    run = runfolder.make_sweep_run(tmp_path, n_steps=3)
    before = hashes(run)
    for victim in ("manifest.json", "analysis.json", "frames/step0000_f00.png"):
        target = run / victim
        if not target.exists():
            continue
        assert main(["report", str(run), "--out", str(target)]) == 2
        err = capsys.readouterr().err
        no_traceback(err)
        assert "--out would overwrite a file of the run folder; refusing" in err
    assert hashes(run) == before
