"""Items 9-11: plans that cannot succeed are caught before the first move; an interrupted run
still gets a report (verdict INCOMPLETE)."""

from __future__ import annotations

import errno
import json
import shutil
from pathlib import Path

import pytest

from inspection.cli import main
from tests.helpers.files import hashes, no_traceback
from tests.helpers.recipes import mini_sweep

MINI = mini_sweep()


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_item09_non_finite_numbers_are_refused(tmp_path, capsys, value):
    recipe = tmp_path / "bad.toml"
    recipe.write_text(MINI.replace("step_um = 30.0", f"step_um = {value}"))
    before = hashes(tmp_path)
    assert main(["run", str(recipe), "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    no_traceback(err)
    assert f"bad.toml: sweep.step_um: {float(value)!r} is not a finite number" in err
    assert hashes(tmp_path) == before and not (tmp_path / "runs").exists()


def test_item09_a_sweep_leaving_the_travel_is_refused_before_it_starts(tmp_path, capsys):
    recipe = tmp_path / "far.toml"
    recipe.write_text(MINI.replace("start_mm = 0.0", "start_mm = 24.95"))
    assert main(["run", str(recipe), "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    no_traceback(err)
    assert "step 2 moves to 25.01" in err and "outside the stage travel 0 .. 25 mm" in err
    assert "nothing was moved" in err and "--resume" not in err
    assert not (tmp_path / "runs").exists()  # no run folder, no step measured


def test_item10_dry_run_checks_free_space_where_out_is(tmp_path, capsys, monkeypatch):
    recipe = tmp_path / "mini.toml"
    recipe.write_text(MINI)
    small = tmp_path / "small"
    small.mkdir()
    real = shutil.disk_usage

    def usage(path):  # a 3 MB file system mounted at small/
        if Path(path).resolve() == small.resolve():
            return type(real(path))(3_000_000, 2_000_000, 1_000_000)
        return real(path)

    monkeypatch.setattr(shutil, "disk_usage", usage)
    assert main(["run", "--dry-run", str(recipe), "--out", str(small / "runs")]) == 1
    out = capsys.readouterr().out
    assert "dry run: OK" not in out and "only 1 MB are free" in out
    assert main(["run", "--dry-run", str(recipe), "--out", str(tmp_path / "runs")]) == 0


def test_item10_a_full_disk_is_an_io_error_with_its_own_exit_code(tmp_path, capsys, monkeypatch):
    import inspection.store as store

    recipe = tmp_path / "mini.toml"
    recipe.write_text(MINI)
    real = store.atomic_write_bytes

    def full(path, data):
        if "step0001" in str(path):
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, data)

    monkeypatch.setattr(store, "atomic_write_bytes", full)
    status = main(["run", str(recipe), "--no-report", "--out", str(tmp_path / "runs")])
    err = capsys.readouterr().err
    assert status == 8, err
    no_traceback(err)
    assert "No space left on device" in err and "--resume" in err
    (run_dir,) = (tmp_path / "runs").iterdir()
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and len(manifest["steps"]) == 1
    files = hashes(run_dir)
    for name, digest in manifest["steps"][0]["sha256"].items():  # step 0 kept whole
        assert files[name] == digest
    assert not [n for n in files if ".tmp" in n]


def test_item11_an_interrupted_run_gets_a_report_marked_incomplete(tmp_path, capsys,
                                                                   monkeypatch):
    from pypdf import PdfReader

    from tests.helpers import runfolder

    monkeypatch.setenv("OCFN_REPORT_3D", "0")
    run = runfolder.make_sweep_run(tmp_path, n_steps=4)
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["steps"] = manifest["steps"][:2]
    manifest["status"] = "interrupted"
    (run / "manifest.json").write_text(json.dumps(manifest, indent=2))
    (run / "analysis.json").unlink()  # stopped before any analysis was written
    before = hashes(run)
    assert main(["report", str(run)]) == 0, capsys.readouterr().err
    first_page = PdfReader(run / "report.pdf").pages[0].extract_text()
    assert "INCOMPLETE" in first_page and "interrupted" in first_page
    after = hashes(run)
    assert {k: after[k] for k in before} == before  # the run's own files untouched
