"""``ocfn calibrate``: inputs, layouts, errors, the RMS gate, and the warnings downstream."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from inspection.cameras import VirtualRig
from inspection.cli import main


def test_cli_writes_the_calibration(board_frames, tmp_path, capsys):
    rig, folder, frames = board_frames
    out = tmp_path / "calib.json"
    (folder / "notes.txt").write_text("ignored")
    rc = main(["calibrate", str(folder), "--board", "9x6", "--square", "4", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "overall RMS reprojection error" in text and "pose01.png" in text
    data = json.loads(out.read_text())
    assert data["format"] == "ocfn-calibration/1"
    assert data["metadata"]["fit"]["frames_used"] == len(frames)
    assert data["metadata"]["layout_source"] == "the reference rig layout"
    # the same frames with the layout from a template and from explicit ROIs
    template = rig.write_calibration(tmp_path / "rig.json")
    rc = main(["calibrate", str(folder / "pose01.png"), str(folder / "pose02.png"),
               str(folder / "pose03.png"), "--board", "9x6", "--square", "4",
               "--out", str(tmp_path / "t.json"), "--template", str(template)])
    assert rc == 0
    lx, ly, lw, lh = rig.calibration.left.roi
    rx, ry, rw, rh = rig.calibration.right.roi
    rc = main(["calibrate", *(str(folder / f"pose0{i}.png") for i in (1, 2, 3)), "--board",
               "9x6", "--square", "4", "--out", str(tmp_path / "r.json"),
               "--roi", f"{lx},{ly},{lw},{lh}",
               "--roi", f"{rx},{ry},{rw},{rh}"])
    assert rc == 0


@pytest.mark.parametrize("extra, match", [
    (["--roi", "1,2,3,4"], "given twice"),
    (["--roi", "1,2,3", "--roi", "1,2,3,4"], "X,Y,W,H"),
    (["--board", "9"], "--board"),
])
def test_cli_errors(board_frames, tmp_path, capsys, extra, match):
    _, folder, _ = board_frames
    args = ["calibrate", str(folder / "pose01.png"), "--board", "9x6", "--square", "4",
            "--out", str(tmp_path / "c.json"), *extra]
    assert main(args) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()


def test_cli_names_a_frame_of_the_wrong_size(board_frames, tmp_path, capsys):
    _, folder, frames = board_frames
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.ascontiguousarray(frames[0][1][:497, :702]))
    rc = main(["calibrate", str(folder / "pose01.png"), str(folder / "pose02.png"), str(small),
               "--board", "9x6", "--square", "4", "--out", str(tmp_path / "c.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "found it in 2" in err
    assert ("small.png: the frame is 702 × 497 px, the layout's raw_size is "
            "3072 × 1300 px") in err


def test_cli_missing_frame(tmp_path, capsys):
    rc = main(["calibrate", str(tmp_path / "none.png"), "--board", "9x6", "--square", "4",
               "--out", str(tmp_path / "c.json")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err


def test_cli_rms_gate(board_frames, tmp_path, capsys):
    _, folder, _ = board_frames
    out = tmp_path / "gate.json"
    args = ["calibrate", *(str(folder / f"pose0{i}.png") for i in (1, 2, 3, 4)), "--board",
            "9x6", "--square", "4", "--out", str(out), "--max-rms-px", "0.001"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "above --max-rms-px 0.001" in err and "worst frames: pose0" in err
    assert not out.exists()
    assert main([*args, "--force"]) == 0
    data = json.loads(out.read_text())
    assert data["metadata"]["fit"]["forced"] is True
    assert data["metadata"]["fit"]["max_rms_px"] == 0.001
    from ocfn.calibration import load_calibration, rms_warning

    cal = load_calibration(out)
    assert rms_warning(cal) is None  # its RMS is below the default 1 px limit
    text = rms_warning(cal, max_rms_px=0.001, source=str(out))
    assert "above the 0.001 px limit" in text and "--force" in text


def test_depth_warns_about_a_poor_calibration(board_frames, tmp_path, capsys, monkeypatch):
    from ocfn import pipeline
    from ocfn.calibration import save_calibration
    from ocfn.errors import OcfnError

    rig, folder, _ = board_frames
    cal = rig.calibration
    poor = type(cal).from_dict({**cal.to_dict(), "metadata": {"fit": {"rms_px": 3.5}}})
    path = save_calibration(poor, tmp_path / "poor.json")

    def stop(*_a, **_k):
        raise OcfnError("stopped after the calibration check")

    monkeypatch.setattr(pipeline, "run_pipeline", stop)
    rc = main(["depth", str(folder / "pose01.png"), "--calib", str(path),
               "--out", str(tmp_path / "d")])
    err = capsys.readouterr().err
    assert rc == 2 and "3.5 px" in err and "above the 1 px limit" in err


def test_cli_left_right_pairs_and_unreadable_frames(board_frames, tmp_path, capsys):
    rig, _, frames = board_frames
    lx, ly, lw, lh = rig.calibration.left.roi
    rx, ry, rw, rh = rig.calibration.right.roi
    (tmp_path / "left").mkdir()
    for name, frame in frames[:4]:  # left: a folder of 16-bit PNGs; right: 8-bit colour JPEGs
        cv2.imwrite(str(tmp_path / "left" / f"L_{name}"), frame[ly:ly + lh, lx:lx + lw])
        right = (frame[ry:ry + rh, rx:rx + rw] >> 4).astype(np.uint8)
        cv2.imwrite(str(tmp_path / f"R_{name[:-4]}.jpg"), cv2.cvtColor(right, cv2.COLOR_GRAY2BGR),
                    [cv2.IMWRITE_JPEG_QUALITY, 95])
    out = tmp_path / "lr.json"
    rc = main(["calibrate", "--left", str(tmp_path / "left"), "--right",
               str(tmp_path / "R_*.jpg"), "--board", "9x6", "--square", "4", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    data = json.loads(out.read_text())
    assert data["metadata"]["fit"]["frames_used"] == 4
    assert data["left"]["roi"] == [0, 0, lw, lh] and data["right"]["roi"] == [lw, 0, rw, rh]
    assert abs(np.linalg.norm(data["T"]) - rig.calibration.baseline_mm) < 0.02
    u = data["metadata"]["uncertainty"]
    assert set(u) >= {"method", "left", "right", "rvec_rad", "T_mm", "baseline_mm",
                      "rectified_focal_px"}
    assert set(u["left"]) == {"fx_px", "fy_px", "cx_px", "cy_px", "dist"}
    assert len(u["left"]["dist"]) == 5 and len(u["T_mm"]) == 3 and u["baseline_mm"] > 0
    # unreadable frames are named with the reason, not "only 0 frame(s) given"
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "a.png").write_text("not an image")
    (tmp_path / "bad" / "b.jpg").write_bytes(b"\xff\xd8 truncated")
    rc = main(["calibrate", str(tmp_path / "bad"), "--board", "9x6", "--square", "4",
               "--out", str(tmp_path / "x.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "a.png" in err and "b.jpg" in err and "cannot decode" in err
    assert "only 0 frame" not in err


def test_cli_charuco(charuco_frames, tmp_path, capsys):
    _, frames = charuco_frames
    for name, frame in frames[:4]:
        cv2.imwrite(str(tmp_path / name), frame)
    out = tmp_path / "c.json"
    rc = main(["calibrate", str(tmp_path), "--board", "charuco:11x8", "--square", "4",
               "--marker", "3", "--dictionary", "DICT_5X5_100", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    fit = json.loads(out.read_text())["metadata"]["fit"]
    assert fit["frames_used"] == 4 and fit["dictionary"] == "DICT_5X5_100"
    assert fit["board_inner_corners"] == [10, 7]


def test_cli_help_names_the_assumed_layout(capsys):
    with pytest.raises(SystemExit):
        main(["calibrate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "Without --roi or --template" in text and "3072x1300" in text
    assert "--left" in text and "charuco:" in text and "--max-rms-px" in text


def test_run_warns_about_a_poor_calibration(tmp_path, capsys):
    from inspection.recipe import load_recipe
    from inspection.run_cli import open_rig
    from ocfn.calibration import save_calibration

    cal = VirtualRig("cards").calibration
    poor = type(cal).from_dict({**cal.to_dict(), "metadata": {"fit": {"rms_px": 2.0}}})
    save_calibration(poor, tmp_path / "poor.json")
    recipe = tmp_path / "shot.toml"
    recipe.write_text('name = "shot"\nkind = "single_shot"\n[rig]\ncalibration = "poor.json"\n'
                      '[rig.camera]\ntype = "virtual"\nscene = "cards"\n')
    with open_rig(load_recipe(recipe)) as (_, _, loaded):
        assert loaded.metadata["fit"]["rms_px"] == 2.0
    err = capsys.readouterr().err
    assert "warning:" in err and "poor.json" in err and "above the 1 px limit" in err
