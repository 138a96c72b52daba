"""Stereo calibration on frames rendered by the virtual rig, and the ``ocfn calibrate`` CLI."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from inspection.calibrate import Layout, calibrate_stereo, find_corners, parse_board
from inspection.cameras import VirtualRig
from inspection.cli import main
from inspection.errors import CameraError

POSES = (1, 2, 3, 4, 5, 8, 9)  # tilted about both axes: enough to pin fx, the centres, B


@pytest.fixture(scope="module")
def board_frames(tmp_path_factory):
    """Seven calibration-board frames of the virtual rig, as 16-bit PNG files."""
    rig = VirtualRig("calibration-board", seed=2)
    folder = tmp_path_factory.mktemp("board")
    frames = []
    for pose in POSES:
        frame = rig.capture(pose=pose).frame
        cv2.imwrite(str(folder / f"pose{pose:02d}.png"), frame)
        frames.append((f"pose{pose:02d}.png", frame))
    return rig, folder, frames


def test_calibration_recovers_the_rig(board_frames):
    rig, _, frames = board_frames
    truth = rig.calibration
    fit = calibrate_stereo(frames, board=(9, 6), square_mm=4.0,
                           layout=Layout.from_calibration(truth))
    cal = fit.calibration
    assert fit.failed == [] and len(fit.per_frame) == len(POSES)
    assert fit.rms_px < 0.3
    assert max(max(f["left_rms_px"], f["right_rms_px"]) for f in fit.per_frame) < 0.3
    assert cal.baseline_mm == pytest.approx(truth.baseline_mm, rel=2e-3)
    for view in ("left", "right"):
        K, K_true = getattr(cal, view).K, getattr(truth, view).K
        assert K[0, 0] == pytest.approx(K_true[0, 0], rel=2e-3)
        assert K[1, 1] == pytest.approx(K_true[1, 1], rel=2e-3)
        assert abs(K[0, 2] - K_true[0, 2]) < 10 and abs(K[1, 2] - K_true[1, 2]) < 10
    angle = np.degrees(np.linalg.norm(cv2.Rodrigues(cal.R @ truth.R.T)[0]))
    assert angle < 0.15  # the true rotation is 0.12°: weakly pinned by seven frames
    stats = cal.metadata["fit"]
    assert stats["rms_px"] == pytest.approx(fit.rms_px)
    assert stats["frames_used"] == len(POSES) and stats["square_mm"] == 4.0


def test_failed_frames_are_named(board_frames):
    rig, _, frames = board_frames
    blank = ("blank.png", np.full_like(frames[0][1], 200))
    small = ("small.png", frames[0][1][:100, :100])
    fit = calibrate_stereo([*frames[:3], blank, small], board=(9, 6), square_mm=4.0,
                           layout=Layout.from_calibration(rig.calibration))
    reasons = {f["name"]: f["reason"] for f in fit.failed}
    assert "left and right view" in reasons["blank.png"]
    assert "raw_size" in reasons["small.png"]
    assert fit.used == [n for n, _ in frames[:3]]
    with pytest.raises(CameraError, match=r"at least 3 frames, found it in 2 .*blank.png"):
        calibrate_stereo([*frames[:2], blank], board=(9, 6), square_mm=4.0,
                         layout=Layout.from_calibration(rig.calibration))
    with pytest.raises(CameraError, match="--square"):
        calibrate_stereo(frames, board=(9, 6), square_mm=0.0, layout=Layout.reference())


def test_corners_are_listed_from_the_top_left(board_frames):
    _, _, frames = board_frames
    x, y, w, h = Layout.reference().left_roi
    view = frames[0][1][y:y + h, x:x + w]
    a = find_corners(view, (9, 6))
    b = find_corners(view[::-1, ::-1].copy(), (9, 6))  # the board seen upside down
    assert a is not None and b is not None
    assert (a[-1, 0] - a[0, 0]).sum() > 0 and (b[-1, 0] - b[0, 0]).sum() > 0
    assert find_corners(view, (5, 4)) is None or find_corners(view, (5, 4)).shape == (20, 1, 2)


@pytest.mark.parametrize("text, expected", [("9x6", (9, 6)), ("7X5", (7, 5)), ("4×3", (4, 3))])
def test_parse_board(text, expected):
    assert parse_board(text) == expected


@pytest.mark.parametrize("text", ["9", "9x", "axb", "1x6"])
def test_parse_board_rejects(text):
    with pytest.raises(CameraError, match="--board"):
        parse_board(text)


def test_cli_writes_the_calibration(board_frames, tmp_path, capsys):
    rig, folder, _ = board_frames
    out = tmp_path / "calib.json"
    (folder / "notes.txt").write_text("ignored")
    rc = main(["calibrate", str(folder), "--board", "9x6", "--square", "4", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "overall RMS reprojection error" in text and "pose01.png" in text
    data = json.loads(out.read_text())
    assert data["format"] == "ocfn-calibration/1"
    assert data["metadata"]["fit"]["frames_used"] == len(POSES)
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


def test_cli_missing_frame(tmp_path, capsys):
    rc = main(["calibrate", str(tmp_path / "none.png"), "--board", "9x6", "--square", "4",
               "--out", str(tmp_path / "c.json")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err
