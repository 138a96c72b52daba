"""The stereo fit on frames rendered by the virtual rig: recovery, frame screens, ChArUco."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from inspection.calibrate import Layout, calibrate_stereo, detect_view, make_board
from inspection.calibrate.screening import split_frame
from inspection.errors import CameraError


def test_calibration_recovers_the_rig(board_frames):
    rig, _, frames = board_frames
    truth = rig.calibration
    fit = calibrate_stereo(frames, board=(9, 6), square_mm=4.0,
                           layout=Layout.from_calibration(truth))
    cal = fit.calibration
    assert fit.failed == [] and len(fit.per_frame) == len(frames)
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
    assert stats["frames_used"] == len(frames) and stats["square_mm"] == 4.0


def test_failed_frames_are_named(board_frames):
    rig, _, frames = board_frames
    blank = ("blank.png", np.full_like(frames[0][1], 200))
    small = ("small.png", frames[0][1][:497, :702])  # not square: width and height differ
    fit = calibrate_stereo([*frames[:3], blank, small], board=(9, 6), square_mm=4.0,
                           layout=Layout.from_calibration(rig.calibration))
    reasons = {f["name"]: f["reason"] for f in fit.failed}
    assert "left and right view" in reasons["blank.png"]
    w, h = rig.calibration.raw_size
    assert reasons["small.png"] == (f"the frame is 702 × 497 px, the layout's raw_size "
                                    f"is {w} × {h} px")
    assert fit.used == [n for n, _ in frames[:3]]
    with pytest.raises(CameraError, match=r"at least 3 frames, found it in 2 .*blank.png"):
        calibrate_stereo([*frames[:2], blank], board=(9, 6), square_mm=4.0,
                         layout=Layout.from_calibration(rig.calibration))
    with pytest.raises(CameraError, match="--square"):
        calibrate_stereo(frames, board=(9, 6), square_mm=0.0, layout=Layout.reference())


def test_split_frame_names_the_sizes_width_by_height():
    layout = Layout((30, 10), (0, 0, 12, 10), (15, 0, 12, 10), 0.0024)
    left, right = split_frame(np.zeros((10, 30), np.uint8), layout)
    assert left.shape == right.shape == (10, 12)
    assert split_frame(np.zeros((30, 10), np.uint8), layout) == (
        "the frame is 10 × 30 px, the layout's raw_size is 30 × 10 px")
    assert split_frame(np.zeros(30, np.uint8), layout) == (
        "the frame is an array of shape (30,), the layout's raw_size is 30 × 10 px")
    pair = (np.zeros((10, 12), np.uint8), np.zeros((12, 10), np.uint8))
    assert split_frame(pair, layout) == (
        "the right image is 10 × 12 px, its view is 12 × 10 px")


def _rotated_detect(which):
    """A detector that sees the ``which`` view of every frame upside down (rotated 180°) and
    maps the corners back to the view's pixels, so only the detector's listing order changes."""
    calls = {"n": 0}

    def detect(view, board):
        side = ("left", "right")[calls["n"] % 2]
        calls["n"] += 1
        if side != which:
            return detect_view(view, board)
        h, w = view.shape[:2]
        found = detect_view(np.ascontiguousarray(view[::-1, ::-1]), board)
        if found is not None:
            found.points = np.array([w - 1.0, h - 1.0], np.float32) - found.points
        return found

    return detect


@pytest.mark.parametrize("which", ["right", "left"])
def test_a_view_seen_upside_down_calibrates_the_same(board_frames, which):
    rig, _, frames = board_frames
    layout = Layout.from_calibration(rig.calibration)
    ref = calibrate_stereo(frames, board=(9, 6), square_mm=4.0, layout=layout).calibration
    fit = calibrate_stereo(frames, board=(9, 6), square_mm=4.0, layout=layout,
                           detect=_rotated_detect(which))
    cal = fit.calibration
    assert fit.failed == []
    assert cal.baseline_mm == pytest.approx(ref.baseline_mm, rel=1e-4)
    for view in ("left", "right"):
        assert np.allclose(getattr(cal, view).K, getattr(ref, view).K, rtol=1e-4, atol=1.0)
    assert np.allclose(cal.T, ref.T, atol=2e-3)
    assert fit.rms_px == pytest.approx(ref.metadata["fit"]["rms_px"], abs=0.01)


def test_a_mismatched_pair_is_dropped_and_named(board_frames):
    rig, _, frames = board_frames
    layout = Layout.from_calibration(rig.calibration)
    x, y, w, h = layout.right_roi
    mixed = frames[0][1].copy()
    mixed[y:y + h, x:x + w] = frames[4][1][y:y + h, x:x + w]  # right view of another pose
    fit = calibrate_stereo([*frames, ("mixed.png", mixed)], board=(9, 6), square_mm=4.0,
                           layout=layout)
    reasons = {f["name"]: f["reason"] for f in fit.failed}
    assert list(reasons) == ["mixed.png"] and "mismatched" in reasons["mixed.png"]
    assert fit.used == [n for n, _ in frames]
    assert fit.calibration.metadata["fit"]["frames_failed"] == ["mixed.png"]
    truth = rig.calibration
    assert fit.calibration.baseline_mm == pytest.approx(truth.baseline_mm, rel=2e-3)


def test_an_outlier_frame_is_rejected_and_refitted(board_frames):
    rig, _, frames = board_frames
    layout = Layout.from_calibration(rig.calibration)
    calls = {"n": 0}

    def detect(view, board):  # one corner of one view of the last frame 4 px off
        found = detect_view(view, board)
        calls["n"] += 1
        if calls["n"] == 2 * len(frames) and found is not None:
            found.points[20, 0] += np.float32([4.0, -3.0])
        return found

    fit = calibrate_stereo(frames, board=(9, 6), square_mm=4.0, layout=layout, detect=detect)
    last = frames[-1][0]
    assert fit.rejected == [last] and last not in fit.used
    assert any(f["name"] == last and "rejected" in f["reason"] for f in fit.failed)
    assert fit.rms_px < 0.3


def test_charuco_board_on_the_virtual_rig(charuco_frames):
    rig, frames = charuco_frames
    truth = rig.calibration
    board = make_board("charuco:11x8", square_mm=4.0, marker_mm=3.0, dictionary="DICT_5X5_100")
    fit = calibrate_stereo(frames, board=board, layout=Layout.from_calibration(truth))
    cal = fit.calibration
    assert fit.failed == [] and fit.rms_px < 0.3
    assert cal.baseline_mm == pytest.approx(truth.baseline_mm, rel=2e-3)
    for view in ("left", "right"):
        assert getattr(cal, view).K[0, 0] == pytest.approx(getattr(truth, view).K[0, 0],
                                                           rel=2e-3)
    assert cal.metadata["fit"]["board"].startswith("charuco:11x8")


def test_a_recipe_calibration_above_the_rms_limit_writes_nothing(board_frames, tmp_path,
                                                                  monkeypatch):
    """A calibration recipe's fit (``solve_calibration``) applies the same RMS gate as
    ``ocfn calibrate``."""
    from types import SimpleNamespace

    import ocfn.calibration
    from inspection.analysis.calibration_fit import solve_calibration

    rig, folder, frames = board_frames
    store = SimpleNamespace(manifest={"steps": [{"frames": [name for name, _ in frames[:4]]}]},
                            path=lambda name: (folder if name.endswith(".png") else tmp_path)
                            / name)
    spec = SimpleNamespace(board=(9, 6), square_mm=4.0)
    passed = solve_calibration(store, spec, rig.calibration)
    assert passed["rms_px"] < 0.3 and (tmp_path / "calibrated.json").exists()
    (tmp_path / "calibrated.json").unlink()
    monkeypatch.setattr(ocfn.calibration, "DEFAULT_MAX_RMS_PX", 0.001)
    failed = solve_calibration(store, spec, rig.calibration)
    assert failed["rms_px"] is None and failed["frames_used"] == 4
    assert "above the limit 0.001 px" in failed["error"]
    assert "worst frames: pose0" in failed["error"]
    assert not (tmp_path / "calibrated.json").exists()
