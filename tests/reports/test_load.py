"""Reading and validating run folders: every broken-folder branch is a clear ReportError."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from reports import ReportError, build_report, load_run


def _edit_json(path: Path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def test_load_reads_a_valid_sweep(fresh_sweep):
    run = load_run(fresh_sweep)
    assert run.run_id == "20261212T130501Z_resolution-30um"
    assert run.kind == "stage_sweep" and run.verdict == "PASS"
    assert [s.index for s in run.steps] == [0, 1, 2]
    assert run.recipe["name"] == "resolution-30um"
    assert run.warnings == []
    depth = run.read_depth(1)
    assert depth.dtype == np.float32 and depth.shape == (72, 96)
    assert np.isnan(depth).any() and np.nanmedian(depth) == pytest.approx(212.53, abs=0.01)
    assert run.projection(0).shape == (3, 4)


def test_missing_folder(tmp_path):
    with pytest.raises(ReportError, match="does not exist"):
        load_run(tmp_path / "nowhere")


def test_missing_manifest(fresh_sweep):
    (fresh_sweep / "manifest.json").unlink()
    with pytest.raises(ReportError, match=r"manifest\.json: file is missing"):
        load_run(fresh_sweep)


def test_manifest_not_json(fresh_sweep):
    (fresh_sweep / "manifest.json").write_text("{not json")
    with pytest.raises(ReportError, match=r"manifest\.json: not valid JSON"):
        load_run(fresh_sweep)


def test_manifest_not_an_object(fresh_sweep):
    (fresh_sweep / "manifest.json").write_text("[1, 2]")
    with pytest.raises(ReportError, match="expected a JSON object, got list"):
        load_run(fresh_sweep)


def test_wrong_manifest_format(fresh_sweep):
    _edit_json(fresh_sweep / "manifest.json", lambda d: d.update(format="ocfn-run/9"))
    with pytest.raises(ReportError, match=r"'format' must be 'ocfn-run/1', got 'ocfn-run/9'"):
        load_run(fresh_sweep)


def test_manifest_without_run_id(fresh_sweep):
    _edit_json(fresh_sweep / "manifest.json", lambda d: d.pop("run_id"))
    with pytest.raises(ReportError, match="missing key 'run_id'"):
        load_run(fresh_sweep)


def test_step_without_index(fresh_sweep):
    _edit_json(fresh_sweep / "manifest.json", lambda d: d["steps"][1].pop("index"))
    with pytest.raises(ReportError, match=r"steps\[1\] must be an object with an integer"):
        load_run(fresh_sweep)


def test_missing_analysis_names_the_run_status(fresh_sweep):
    (fresh_sweep / "analysis.json").unlink()
    with pytest.raises(ReportError, match=r"analysis\.json: file is missing \(run status "
                                          r"'completed'\)"):
        build_report(fresh_sweep)
    assert not (fresh_sweep / "report.pdf").exists()


def test_wrong_analysis_format(fresh_sweep):
    _edit_json(fresh_sweep / "analysis.json", lambda d: d.update(format="ocfn-analysis/0"))
    with pytest.raises(ReportError, match="'format' must be 'ocfn-analysis/1'"):
        load_run(fresh_sweep)


def test_bad_verdict(fresh_sweep):
    _edit_json(fresh_sweep / "analysis.json", lambda d: d.update(verdict="OK"))
    with pytest.raises(ReportError, match=r"'verdict' must be one of .*got 'OK'"):
        load_run(fresh_sweep)


def test_criterion_without_status(fresh_sweep):
    _edit_json(fresh_sweep / "analysis.json", lambda d: d["criteria"][0].pop("status"))
    with pytest.raises(ReportError, match=r"criteria\[0\] is missing 'status'"):
        load_run(fresh_sweep)


def test_plane_without_region(fresh_sweep):
    def change(d):
        d["planes"][0]["bbox_px"] = None
        d["planes"][0]["mask"] = None

    _edit_json(fresh_sweep / "analysis.json", change)
    with pytest.raises(ReportError, match=r"planes\[0\] has neither 'bbox_px' nor 'mask'"):
        load_run(fresh_sweep)


def test_step_response_must_hold_steps(fresh_sweep):
    _edit_json(fresh_sweep / "analysis.json", lambda d: d.update(step_response={"fit": {}}))
    with pytest.raises(ReportError, match="'step_response' must be an object with a 'steps'"):
        load_run(fresh_sweep)


def test_depth_map_of_the_wrong_type(fresh_sweep):
    cv2.imwrite(str(fresh_sweep / "depth" / "step0001.tiff"), np.zeros((72, 96), np.uint16))
    run = load_run(fresh_sweep)
    with pytest.raises(ReportError, match=r"step0001\.tiff: expected a single-channel float32"):
        run.read_depth(1)


def test_paths_may_not_leave_the_run_folder(fresh_sweep):
    run = load_run(fresh_sweep)
    with pytest.raises(ReportError, match="points outside the run folder"):
        run.file("../elsewhere.tiff")


def test_unknown_step(fresh_sweep):
    with pytest.raises(ReportError, match=r"no step with index 7 \(steps present: \[0, 1, 2\]\)"):
        load_run(fresh_sweep).read_depth(7)


def test_changed_recipe_and_missing_calibration_are_warnings(fresh_sweep):
    recipe = fresh_sweep / "recipe.toml"
    recipe.write_text(recipe.read_text() + "# edited after the run\n")
    (fresh_sweep / "calibration.json").unlink()
    run = load_run(fresh_sweep)
    assert "recipe.toml does not match the manifest's sha256" in run.warnings
    assert "calibration.json is missing" in run.warnings
