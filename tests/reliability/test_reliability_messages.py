"""Items 12 and 13: bad input and I/O faults give one clear line and a distinct exit code."""

from __future__ import annotations

import errno
import json
import tempfile

import pytest

from inspection.cli import main
from tests.helpers.files import ROOT, hashes, no_traceback, run_ocfn
from tests.helpers.recipes import mini_sweep
from tests.helpers.stereo_scene import calibration, make_scene, raw_frame

MINI = mini_sweep()


def test_item12_a_recipe_that_is_not_utf8(tmp_path, capsys):
    recipe = tmp_path / "latin1.toml"
    # name, kind, then the description: its 0xe9 stands on line 3
    recipe.write_bytes(mini_sweep(name="mini", description="d\xe9p").encode("latin-1"))
    assert main(["run", "--dry-run", str(recipe)]) == 2
    err = capsys.readouterr().err
    no_traceback(err)
    assert "latin1.toml: not UTF-8 text (byte 0xe9 at line 3" in err
    assert len(err.strip().splitlines()) == 1


def test_item12_a_read_only_output_for_ocfn_depth(tmp_path, capsys, monkeypatch):
    import cv2

    from ocfn.calibration import save_calibration

    left, right, _ = make_scene()
    cal = calibration()
    save_calibration(cal, tmp_path / "calibration.json")
    cv2.imwrite(str(tmp_path / "frame.png"), raw_frame(left, right, cal))
    before = hashes(tmp_path)

    def read_only(*args, dir=None, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", str(dir))

    monkeypatch.setattr(tempfile, "mkdtemp", read_only)
    status = main(["depth", str(tmp_path / "frame.png"), "--calib",
                   str(tmp_path / "calibration.json"), "--out", str(tmp_path / "out"),
                   "--no-refine"])
    err = capsys.readouterr().err
    assert status == 8, err
    no_traceback(err)
    assert err.startswith("ocfn depth: error: I/O error: ") and "Read-only file system" in err
    assert hashes(tmp_path) == before


def test_item12_a_corrupted_journal(interrupted_run, capsys):
    path = interrupted_run / "manifest.json"
    manifest = json.loads(path.read_text())
    del manifest["steps"][1]["index"]
    path.write_text(json.dumps(manifest))
    before = hashes(interrupted_run)
    assert main(["run", "--resume", str(interrupted_run), "--no-report"]) == 2
    err = capsys.readouterr().err
    no_traceback(err)
    assert "manifest.json: steps[1] needs 'index', an integer >= 0, got None" in err
    assert main(["report", str(interrupted_run)]) == 2
    assert "steps[1] must be an object with an integer 'index'" in capsys.readouterr().err
    assert hashes(interrupted_run) == before


def test_item13_a_utf8_bom_is_accepted(tmp_path, capsys):
    recipe = tmp_path / "bom.toml"
    recipe.write_bytes(b"\xef\xbb\xbf" + MINI.encode("utf-8"))
    assert main(["run", "--dry-run", str(recipe)]) == 0
    assert "dry run: OK" in capsys.readouterr().out


def test_item13_empty_name_is_refused(tmp_path, capsys):
    recipe = tmp_path / "noname.toml"
    recipe.write_text(MINI.replace('name = "mini-sweep"', 'name = ""'))
    assert main(["run", str(recipe), "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert "noname.toml: name: '' is empty (it names the run folder); give a name such as " \
           "'noname'" in err
    assert not (tmp_path / "runs").exists()


def test_item13_calibration_T_as_a_string(tmp_path, capsys):
    from ocfn.calibration import load_calibration

    path = tmp_path / "c.json"
    data = calibration().to_dict()
    data["T"] = "-4"
    path.write_text(json.dumps(data))
    with pytest.raises(Exception) as info:
        load_calibration(path)
    assert "calibration key 'T': must have shape [3] (a list of 3 numbers), got str '-4'" \
        in str(info.value)


def test_item13_stage_targets_nan_and_just_outside(tmp_path):
    far = run_ocfn("stage", "move", "--port", "sim://?time_scale=50", "25.0000001")
    assert far.returncode == 3
    assert "25.0000001 mm is outside the travel 0–25 mm" in far.stderr
    for text in ("nan", "inf"):
        bad = run_ocfn("stage", "move", "--port", "sim://", text)
        assert bad.returncode == 2, bad.stderr
        no_traceback(bad.stderr)
        assert "expected a finite number of mm" in bad.stderr


def test_item13_exit_codes_are_one_table_used_everywhere():
    import exitcodes
    import inspection.cli as cli
    from inspection.errors import CameraError, RunError
    from ocfn.errors import OcfnError
    from reports.errors import ReportError
    from stage.errors import LimitError, PortInUseError, StageTimeoutError

    assert [c for c, _ in exitcodes.TABLE] == [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 130]
    assert cli.exit_code(OcfnError("x")) == cli.exit_code(ReportError("x")) == 2
    assert cli.exit_code(RunError("x")) == cli.exit_code(CameraError("x")) == 2
    assert cli.exit_code(LimitError("x")) == 3 and cli.exit_code(StageTimeoutError("x")) == 4
    assert cli.exit_code(PortInUseError("x")) == 5
    assert cli.exit_code(OSError(errno.ENOSPC, "full")) == 8
    assert cli.exit_code(KeyboardInterrupt()) == 130
    readme = (ROOT / "README.md").read_text()
    for code, meaning in exitcodes.TABLE:
        assert f"| {code} | {meaning} |" in readme


def test_item13_cjk_and_emoji_run_names_are_drawn_by_embedded_fonts(tmp_path, monkeypatch):
    from pypdf import PdfReader

    from reports.fonts import FALLBACKS, _find
    from tests.helpers import runfolder

    for name, files in FALLBACKS[1:]:  # scripts/setup installs them
        if _find(files) is None:
            pytest.skip(f"no font for {name} on this machine (scripts/setup installs one)")
    monkeypatch.setenv("OCFN_REPORT_3D", "0")
    run = runfolder.make_sweep_run(tmp_path, n_steps=3)
    name = "测量-α-😀"
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["recipe"]["name"] = name
    manifest["run_id"] = f"20261212T130501Z_{name}"
    (run / "manifest.json").write_text(json.dumps(manifest, ensure_ascii=False))
    analysis = json.loads((run / "analysis.json").read_text())
    analysis["run_id"] = manifest["run_id"]
    (run / "analysis.json").write_text(json.dumps(analysis))
    before = hashes(run)
    assert main(["report", str(run)]) == 0
    reader = PdfReader(run / "report.pdf")
    page = reader.pages[0]
    fonts = {str(f["/BaseFont"]).split("+")[-1] for f in page["/Resources"]["/Font"].values()}
    assert {"DroidSansFallback", "DejaVuSans"} <= fonts, fonts  # embedded, with the glyphs
    from reports.fonts import MISSING, font_for

    assert font_for("😀") is not None and not MISSING  # every character had a glyph
    text = page.extract_text()
    # (reportlab's ToUnicode map truncates code points above U+FFFF, so the emoji is drawn but
    # does not extract back; the rendered page shows it)
    assert "run 20261212T130501Z_测量-α-" in text
    after = hashes(run)
    assert {k: after[k] for k in before} == before
