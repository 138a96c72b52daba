"""The run folder's schema (``runformat``): records, journal checks, readers and writers."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import runformat
from runformat import (
    AnalysisHeader,
    CalibrationRef,
    ManifestHeader,
    RecipeRef,
    RunFolderError,
    parse_steps,
)


class Refused(Exception):
    """The caller's own error class."""


def test_a_new_manifest_round_trips_through_its_record():
    header = ManifestHeader(run_id="20261212T130501Z_sweep", software_version="0.1.0",
                            recipe=RecipeRef(name="sweep", kind="stage_sweep", file="recipe.toml",
                                             sha256="ab"),
                            calibration=CalibrationRef(file="calibration.json", sha256="cd"),
                            stage=None, camera={"type": "virtual"},
                            started_utc="2026-12-12T13:05:01Z")
    d = header.to_dict()
    assert list(d) == ["format", "run_id", "software_version", "recipe", "calibration", "stage",
                       "camera", "operator", "started_utc", "ended_utc", "status", "error",
                       "resumed_utc", "steps"]
    assert d["format"] == runformat.MANIFEST_FORMAT and d["status"] == "running"
    assert list(d["recipe"]) == ["name", "kind", "file", "sha256"]
    assert ManifestHeader.from_dict(json.loads(json.dumps(d))) == header


def test_a_lenient_header_of_a_hand_edited_manifest():
    header = ManifestHeader.from_dict({"run_id": "x", "recipe": "not a table", "stage": [1]})
    assert header.recipe.file == runformat.RECIPE and header.recipe.sha256 is None
    assert header.calibration.file == runformat.CALIBRATION
    assert header.stage is None and header.camera == {} and header.status == "unknown"


def test_the_journal_check_names_the_entry_in_the_callers_error(tmp_path):
    path = tmp_path / "manifest.json"
    steps = parse_steps({"steps": [{"index": 0, "commanded_mm": "5", "frames": ["f.png"],
                                    "regions": [{"mask": "m.png"}, 3]}]}, path)
    assert steps[0].commanded_mm == 5.0 and steps[0].frames == ("f.png",)
    assert steps[0].regions == ({"mask": "m.png"},)
    for bad, match in [({"steps": {}}, "'steps' must be a list"),
                       ({"steps": [[]]}, r"steps\[0\] must be an object with an integer 'index'"),
                       ({"steps": [{"index": True}]}, r"steps\[0\] needs 'index'"),
                       ({"steps": [{"index": 0, "frames": [1]}]}, "list of file names"),
                       ({"steps": [{"index": 0, "regions": {}}]}, "regions must be a list"),
                       ({"steps": [{"index": 0, "measured_mm": "x"}]}, "non-numeric position")]:
        with pytest.raises(Refused, match=match):
            parse_steps(bad, path, error=Refused)


def test_step_files_lists_every_file_an_entry_names():
    entry = {"frames": ["frames/a.png"], "depth": "depth/a.tiff", "summary": None,
             "truth": "truth/a.tiff", "regions": [{"mask": "regions/a.png"}, {"mask": None}]}
    assert runformat.step_files(entry) == ["frames/a.png", "depth/a.tiff", "truth/a.tiff",
                                           "regions/a.png"]
    assert runformat.frame_file(3, 1) == "frames/step0003_f01.png"
    assert runformat.mask_file(0, "card-8") == "regions/step0000_card-8.png"


def test_the_analysis_header_checks_what_a_report_needs(tmp_path):
    path = tmp_path / "analysis.json"
    d = runformat.new_analysis("run", "card_depth", planes=[])
    d["verdict"] = "PASS"
    header = AnalysisHeader.from_dict(d, path)
    assert header.verdict == "PASS" and header.kind == "card_depth" and header.criteria == ()
    for change, match in [({"format": "x"}, "'format' must be"), ({"verdict": "MAYBE"}, "one of"),
                          ({"criteria": [{"name": "a"}]}, r"criteria\[0\] is missing 'status'"),
                          ({"step_response": {}}, "'steps' list")]:
        with pytest.raises(RunFolderError, match=match):
            AnalysisHeader.from_dict({**d, **change}, path)


def test_json_has_no_nan_and_keeps_numpy_values(tmp_path):
    data = {"a": np.float32(np.nan), "b": (np.int64(2), np.bool_(True)), "c": Path("x"),
            "d": np.array([1.5, np.inf])}
    assert json.loads(runformat.json_bytes(data)) == {"a": None, "b": [2, True], "c": "x",
                                                      "d": [1.5, None]}
    assert runformat.finite_or_none("2.5") == 2.5 and runformat.finite_or_none(-np.inf) is None
    (tmp_path / "list.json").write_text("[1]")
    with pytest.raises(Refused, match=r"list\.json: expected a JSON object"):
        runformat.read_json(tmp_path / "list.json", error=Refused)


def test_the_readers_keep_or_grey_a_frame_and_check_a_depth_map(tmp_path):
    colour = np.zeros((4, 5, 3), np.uint16)
    colour[..., 2] = 1000  # red, in OpenCV's BGR order
    cv2.imwrite(str(tmp_path / "c.png"), colour)
    kept = runformat.read_frame(tmp_path / "c.png")
    assert kept.shape == (4, 5, 3) and kept.dtype == np.uint16
    grey = runformat.read_frame(tmp_path / "c.png", grey=True)
    assert grey.shape == (4, 5) and grey.dtype == np.uint16 and 0 < grey[0, 0] < 1000
    with pytest.raises(Refused, match="not a readable image"):
        runformat.read_frame(tmp_path / "none.png", error=Refused)
    depth = np.full((3, 4), 212.5, np.float32)
    depth[1, 1] = np.nan
    (tmp_path / "d.tiff").write_bytes(runformat.encode_image(depth, ".tiff"))
    back = runformat.read_float_tiff(tmp_path / "d.tiff")
    assert np.array_equal(back, depth, equal_nan=True)
    cv2.imwrite(str(tmp_path / "u.tiff"), np.zeros((3, 4), np.uint16))
    with pytest.raises(Refused, match="expected a single-channel float32"):
        runformat.read_float_tiff(tmp_path / "u.tiff", error=Refused)
    cv2.imwrite(str(tmp_path / "m.png"), np.where(np.eye(3, 4) > 0, 255, 0).astype(np.uint8))
    assert runformat.read_mask(tmp_path / "m.png", (3, 4)).sum() == 3
    with pytest.raises(Refused, match="mask is"):
        runformat.read_mask(tmp_path / "m.png", (4, 4), error=Refused)
