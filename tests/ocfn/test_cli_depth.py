"""Tests of ``ocfn depth`` through the real dispatcher: outputs, modes and refusals."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from inspection.cli import main
from ocfn.calibration import save_calibration
from ocfn.io import read_float_tiff, read_pfm
from tests.helpers.onnx_models import mean_model
from tests.helpers.stereo_scene import calibration, raw_frame

OUTPUTS = {"depth.tiff", "stereo_depth.tiff", "confidence.tiff", "disparity.pfm", "summary.json"}


@pytest.fixture(scope="module")
def files(tmp_path_factory, request):
    scene = request.getfixturevalue("scene")
    left, right, truth = scene
    folder = tmp_path_factory.mktemp("inputs")
    cal = calibration()
    save_calibration(cal, folder / "calibration.json")
    cv2.imwrite(str(folder / "frame.png"), raw_frame(left, right, cal))
    cv2.imwrite(str(folder / "left.png"), left)
    cv2.imwrite(str(folder / "right.png"), right)
    return folder, truth


def _run(*argv):
    return main(["depth", *map(str, argv)])


def _rectified(folder):
    """``ocfn depth`` arguments for the scene's rectified pair over its depth range."""
    return ("--left", folder / "left.png", "--right", folder / "right.png",
            "--calib", folder / "calibration.json", "--depth-range", "220,320")


def test_frame_mode_writes_every_output(files, tmp_path, capsys):
    folder, truth = files
    out = tmp_path / "out"
    rc = _run(folder / "frame.png", "--calib", folder / "calibration.json", "--out", out)
    assert rc == 0
    assert {p.name for p in out.iterdir()} == OUTPUTS
    depth = read_float_tiff(out / "depth.tiff")
    assert depth.dtype == np.float32 and depth.shape == truth.shape
    assert np.median(np.abs(depth - truth)[:, 60:]) < 0.5
    stereo = read_float_tiff(out / "stereo_depth.tiff")
    assert np.isnan(stereo).any() and np.isfinite(stereo).any()
    confidence = read_float_tiff(out / "confidence.tiff")
    assert 0 <= confidence.min() and confidence.max() <= 1
    disparity = read_pfm(out / "disparity.pfm")
    assert np.isinf(disparity[np.isnan(stereo)]).all()
    summary = json.loads((out / "summary.json").read_text())
    assert {"a", "b", "n"} <= set(summary["fit"]) and summary["fit"]["n"] > 0
    assert summary["timings_s"]["total"] > 0 and "stereo" in summary["timings_s"]
    assert 0 < summary["valid_fraction"] < 1
    assert np.array(summary["R1"]).shape == (3, 3) and np.array(summary["P1"]).shape == (3, 4)
    printed = capsys.readouterr().out
    assert "stereo" in printed and "total" in printed and "a = " in printed
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left


def test_rectified_mode_depth_range_and_options(files, tmp_path):
    folder, truth = files
    out = tmp_path / "rect"
    rc = _run(
        "--left", folder / "left.png", "--right", folder / "right.png",
        "--calib", folder / "calibration.json", "--out", out,
        "--depth-range", "220,320", "--mono", "none", "--fusion", "paper", "--no-refine",
    )  # fmt: skip
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["depth_range_mm"] == [220.0, 320.0] and summary["mono"] == "none"
    assert summary["refine"] is False and summary["R1"] == np.eye(3).tolist()
    depth = read_float_tiff(out / "depth.tiff")
    assert np.median(np.abs(depth - truth)[:, 60:]) < 0.5


def test_existing_output_is_refused_without_overwrite(files, tmp_path, capsys):
    folder, _ = files
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    args = (folder / "frame.png", "--calib", folder / "calibration.json", "--out", out)
    assert _run(*args, "--no-refine") == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "mine"
    # --overwrite replaces only a folder ocfn depth wrote: this one holds the user's file
    assert _run(*args, "--no-refine", "--overwrite") == 2
    assert "not written by 'ocfn depth'" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "mine"
    (out / "keep.txt").unlink()
    assert _run(*args, "--no-refine") == 2  # an empty folder exists too
    ours = tmp_path / "ours"
    ours_args = (*args[:-1], ours)
    assert _run(*ours_args, "--no-refine") == 0
    assert _run(*ours_args, "--no-refine", "--overwrite") == 0
    assert {p.name for p in ours.iterdir()} == OUTPUTS
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ours", "taken"]


def test_failures_leave_nothing_behind(files, tmp_path, capsys):
    folder, _ = files
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((20, 30), np.uint16))
    out = tmp_path / "out"
    assert _run(small, "--calib", folder / "calibration.json", "--out", out) == 2
    assert "raw_size" in capsys.readouterr().err
    missing = tmp_path / "nowhere.onnx"
    frame = folder / "frame.png"
    calib = folder / "calibration.json"
    assert _run(frame, "--calib", calib, "--out", out, "--mono", f"onnx:{missing}") == 2
    assert f"not found: {missing}" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.png"]


def test_stereo_free_result_with_a_model_and_an_error_without(files, tmp_path, capsys):
    folder, _ = files
    flat = tmp_path / "flat.png"
    cal = calibration()
    cv2.imwrite(str(flat), np.full((cal.raw_size[1], cal.raw_size[0]), 900, np.uint16))
    calib = folder / "calibration.json"
    assert _run(flat, "--calib", calib, "--out", tmp_path / "a", "--no-refine") == 2
    assert "no valid disparity" in capsys.readouterr().err
    model = mean_model(tmp_path / "mean.onnx")
    out = tmp_path / "b"
    assert _run(flat, "--calib", calib, "--out", out, "--mono", f"onnx:{model}") == 0
    assert "warning: no stereo match" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fit"]["n"] == 0 and summary["depth_is_metric"] is False


def test_usage_errors(files, tmp_path, capsys):
    folder, _ = files
    calib = folder / "calibration.json"
    frame = folder / "frame.png"
    with pytest.raises(SystemExit) as exit_info:
        _run(frame, "--calib", calib, "--out", tmp_path / "x", "--depth-range", "300")
    assert exit_info.value.code == 2
    assert "MIN,MAX" in capsys.readouterr().err
    assert (
        _run(frame, "--left", frame, "--right", frame, "--calib", calib, "--out", tmp_path / "y")
        == 2
    )
    assert "either FRAME" in capsys.readouterr().err
    assert _run("--left", frame, "--calib", calib, "--out", tmp_path / "z") == 2
    assert "go together" in capsys.readouterr().err
    assert _run(frame, "--calib", tmp_path / "none.json", "--out", tmp_path / "w") == 2



def test_on_reject_start_answers_more_and_says_how_many_are_refined(files, tmp_path):
    folder, _ = files
    common = (*_rectified(folder), "--mono", "none")
    summaries = {}
    for mode in ("nan", "start"):
        out = tmp_path / mode
        assert _run(*common, "--out", out, "--on-reject", mode) == 0
        summaries[mode] = json.loads((out / "summary.json").read_text())
    nan, start = summaries["nan"], summaries["start"]
    assert nan["refined_fraction"] == pytest.approx(nan["valid_fraction"])  # every answer refined
    assert start["valid_fraction"] > nan["valid_fraction"]
    assert start["refined_fraction"] < start["valid_fraction"]
    with pytest.raises(SystemExit) as bad:  # argparse names the choices on stderr
        _run(*common, "--out", tmp_path / "bad", "--on-reject", "drop")
    assert bad.value.code == 2


def test_second_look_is_off_by_default_and_says_how_much_it_answered(files, tmp_path):
    folder, _ = files
    common = (*_rectified(folder), "--mono", "none")
    assert _run(*common, "--out", tmp_path / "plain") == 0
    assert _run(*common, "--out", tmp_path / "looked", "--second-look") == 0
    plain = json.loads((tmp_path / "plain" / "summary.json").read_text())
    looked = json.loads((tmp_path / "looked" / "summary.json").read_text())
    assert plain["second_look_fraction"] is None and "second_look" not in plain["timings_s"]
    assert 0 <= looked["second_look_fraction"] < looked["valid_fraction"]
    assert looked["timings_s"]["second_look"] > 0
    # its answers are not refined pixels; nearly every answer is one or the other (the rest:
    # refined islands joined to the others only through the second look's answers, which the
    # cleaning of the refined pixels alone drops from them)
    both = looked["refined_fraction"] + looked["second_look_fraction"]
    assert looked["valid_fraction"] * 0.99 < both <= looked["valid_fraction"]


def test_normalise_changes_the_pre_filter_of_both_stages(files, tmp_path):
    folder, _ = files
    common = (*_rectified(folder), "--mono", "none")
    assert _run(*common, "--out", tmp_path / "plain") == 0
    assert _run(*common, "--out", tmp_path / "equalised", "--normalise") == 0
    plain = read_pfm(tmp_path / "plain" / "disparity.pfm")
    equalised = read_pfm(tmp_path / "equalised" / "disparity.pfm")
    both = np.isfinite(plain) & np.isfinite(equalised)
    assert both.mean() > 0.3
    assert not np.array_equal(plain[both], equalised[both])  # another data term ...
    assert np.median(np.abs(plain[both] - equalised[both])) < 0.05  # ... the same surface


def test_plane_fill_is_off_by_default_and_says_how_much_it_filled(files, tmp_path):
    folder, _ = files
    common = _rectified(folder)
    summaries, depths = {}, {}
    for name, extra in (("off", ()), ("on", ("--plane-fill",))):
        out = tmp_path / name
        assert _run(*common, "--out", out, *extra) == 0
        summaries[name] = json.loads((out / "summary.json").read_text())
        depths[name] = read_float_tiff(out / "depth.tiff")
    off, on = summaries["off"], summaries["on"]
    assert off["plane_fill"] is False and off["plane_filled_fraction"] == 0
    assert on["plane_fill"] is True
    assert 0 <= on["plane_filled_fraction"] < 1 - on["valid_fraction"]
    assert on["blind_columns_px"] >= 5
    stereo = np.isfinite(read_float_tiff(tmp_path / "on" / "stereo_depth.tiff"))
    np.testing.assert_array_equal(depths["on"][stereo], depths["off"][stereo])


def test_a_calibrated_veil_is_taken_out_unless_no_veil(files, tmp_path):
    folder, _ = files
    data = json.loads((folder / "calibration.json").read_text())
    data.setdefault("metadata", {})["veil"] = {"efficiency": 0.8, "diameter_px": 200.0,
                                               "black_level_dn": 0.0}
    (tmp_path / "veiled.json").write_text(json.dumps(data))
    common = (folder / "frame.png", "--calib", tmp_path / "veiled.json", "--depth-range",
              "220,320")
    assert _run(*common, "--out", tmp_path / "removed") == 0
    assert _run(*common, "--out", tmp_path / "kept", "--no-veil") == 0
    removed = json.loads((tmp_path / "removed" / "summary.json").read_text())["veil"]
    kept = json.loads((tmp_path / "kept" / "summary.json").read_text())["veil"]
    assert removed == {"removed": True, "efficiency": 0.8, "diameter_px": 200.0,
                       "black_level_dn": 0.0}
    assert kept["removed"] is False and "veil = false" in kept["reason"]
    assert _run("--left", folder / "left.png", "--right", folder / "right.png",
                "--calib", tmp_path / "veiled.json", "--depth-range", "220,320",
                "--out", tmp_path / "pair") == 0
    pair = json.loads((tmp_path / "pair" / "summary.json").read_text())["veil"]
    assert pair == {"removed": False, "reason": "a rectified pair is used as given"}
