"""Cameras: the factory, the replay folder camera and the OpenCV camera's error paths."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from inspection.cameras import (
    Camera,
    Capture,
    FolderCamera,
    GroundTruth,
    OpenCVCamera,
    VirtualRig,
    open_camera,
)
from inspection.cameras.opencv import to_mono
from inspection.errors import CameraError


def _write_frames(folder, names, rng):
    frames = {}
    for name in names:
        frame = rng.integers(0, 4096, size=(8, 12), dtype=np.uint16)
        cv2.imwrite(str(folder / name), frame)
        frames[name] = frame
    return frames


def test_folder_camera_replays_in_natural_order(tmp_path, rng):
    frames = _write_frames(tmp_path, ["f10.png", "f2.png", "f1.tiff"], rng)
    (tmp_path / "notes.txt").write_text("not a frame")
    with FolderCamera(tmp_path) as cam:
        assert isinstance(cam, Camera)
        got = [cam.capture() for _ in range(3)]
        assert [c.metadata["source"] for c in got] == ["f1.tiff", "f2.png", "f10.png"]
        for c in got:
            np.testing.assert_array_equal(c.frame, frames[c.metadata["source"]])
            assert c.frame.dtype == np.uint16
        assert [c.metadata["frame_count"] for c in got] == [1, 2, 3]
        with pytest.raises(CameraError, match="exhausted: all 3 frames"):
            cam.capture()


def test_folder_camera_loop_pattern_and_sidecar(tmp_path, rng):
    _write_frames(tmp_path, ["a_f00.png", "b_f00.png", "c_f01.png"], rng)
    (tmp_path / "a_f00.json").write_text(json.dumps({"exposure_ms": 12.5, "gain": 2.0}))
    cam = FolderCamera(tmp_path, pattern="*_f00.png", loop=True)
    assert len(cam) == 2
    first = cam.capture()
    assert first.metadata["exposure_ms"] == 12.5 and first.metadata["gain"] == 2.0
    assert cam.capture().metadata["exposure_ms"] is None
    assert cam.capture().metadata["source"] == "a_f00.png"  # looped
    assert cam.identity()["type"] == "folder"
    cam.close()
    with pytest.raises(CameraError, match="closed"):
        cam.capture()


def test_folder_camera_errors(tmp_path):
    with pytest.raises(CameraError, match="does not exist"):
        FolderCamera(tmp_path / "missing")
    with pytest.raises(CameraError, match="holds no frames"):
        FolderCamera(tmp_path)
    (tmp_path / "broken.png").write_bytes(b"not a png")
    cam = FolderCamera(tmp_path)
    with pytest.raises(CameraError, match="broken.png"):
        cam.capture()
    (tmp_path / "broken.png").unlink()
    cv2.imwrite(str(tmp_path / "ok.png"), np.zeros((4, 4), np.uint8))
    (tmp_path / "ok.json").write_text("{not json")
    with pytest.raises(CameraError, match="ok.json"):
        FolderCamera(tmp_path).capture()


def test_opencv_camera_missing_device_is_a_clear_error(tmp_path):
    cam = OpenCVCamera(str(tmp_path / "no-such-camera.avi"))
    with pytest.raises(CameraError, match="cannot be opened"):
        cam.capture()
    cam.close()


@pytest.mark.parametrize("kwargs, match", [
    ({"average": 0}, "average"),
    ({"bit_depth": 12}, "bit_depth"),
    ({"exposure_ms": -1.0}, "exposure_ms"),
])
def test_opencv_camera_validates_settings(kwargs, match):
    with pytest.raises(CameraError, match=match):
        OpenCVCamera(0, **kwargs)


def test_opencv_camera_averages_frames_of_a_video(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48), False)
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for level in (60, 100, 140):
        writer.write(np.full((48, 64), level, np.uint8))
    writer.release()
    with OpenCVCamera(str(path), average=3) as cam:
        cap = cam.capture()
    assert cap.frame.shape == (48, 64) and cap.frame.dtype == np.uint8
    assert abs(float(cap.frame.mean()) - 100.0) < 2.0  # the mean of 60, 100, 140
    assert cap.metadata["averaged_frames"] == 3 and cap.metadata["frame_count"] == 1


def test_to_mono_conversions():
    assert to_mono(np.full((2, 2), 0x1234, np.uint16), bit_depth=8).tolist() == [[0x12] * 2] * 2
    assert to_mono(np.full((2, 2), 7, np.uint8), bit_depth=16).dtype == np.uint16
    with pytest.raises(CameraError, match="single-channel"):
        to_mono(np.zeros((2, 2, 3), np.uint8), bit_depth=8)
    with pytest.raises(CameraError, match="dtype"):
        to_mono(np.zeros((2, 2), np.float32), bit_depth=8)


def test_open_camera_builds_each_type(tmp_path, rng):
    _write_frames(tmp_path, ["f0.png"], rng)
    cam = open_camera({"type": "folder", "path": "."}, base_dir=tmp_path)
    assert isinstance(cam, FolderCamera) and len(cam) == 1
    assert isinstance(open_camera({"type": "opencv", "device": 3, "average": 2}), OpenCVCamera)
    rig = open_camera({"type": "virtual", "scene": "cards", "seed": 4, "exposure_ms": 10})
    assert isinstance(rig, VirtualRig)
    assert rig.identity() == {"type": "virtual", "scene": "cards", "seed": 4,
                              "exposure_ms": 10.0, "gain": 1.0, "focus_mm": 225.0}


@pytest.mark.parametrize("spec, match", [
    ([], "must be a table"),
    ({"type": "webcam"}, "type must be one of"),
    ({"type": "virtual", "colour": "red"}, "unknown key"),
    ({"type": "virtual", "scene": 3}, "scene must be"),
    ({"type": "virtual", "scene": "no-such-scene"}, "neither a bundled scene"),
    ({"type": "virtual", "seed": 1.5}, "seed must be an integer"),
    ({"type": "virtual", "gain": "high"}, "gain must be a number"),
    ({"type": "folder"}, "need path"),
])
def test_open_camera_rejects_bad_specs(spec, match):
    with pytest.raises(CameraError, match=match):
        open_camera(spec)


def test_ground_truth_mask_and_capture_fields():
    truth = GroundTruth(np.zeros((2, 2), np.float32), np.array([[0, 1], [2, 1]], np.int16),
                        {1: "8", 2: "9"})
    assert truth.mask("8").tolist() == [[False, True], [False, True]]
    with pytest.raises(CameraError, match="no object labelled"):
        truth.mask("K")
    cap = Capture(np.zeros((2, 2), np.uint16), {"frame_count": 1})
    assert cap.truth is None


def _video(path):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 24), False)
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for _ in range(3):
        writer.write(np.full((24, 32), 90, np.uint8))
    writer.release()
    return path


@pytest.mark.parametrize("kind", ["virtual", "folder", "opencv"])
def test_every_camera_honours_the_protocol(kind, tmp_path, rng):
    if kind == "virtual":
        spec = {"type": "virtual", "scene": "inclined-sheet", "seed": 2}
    elif kind == "folder":
        _write_frames(tmp_path, ["a.png", "b.png"], rng)
        spec = {"type": "folder", "path": str(tmp_path)}
    else:
        spec = {"type": "opencv", "device": str(_video(tmp_path / "clip.avi"))}
    with open_camera(spec) as cam:
        assert isinstance(cam, Camera)
        cap = cam.capture()
        assert isinstance(cap, Capture)
        assert cap.frame.ndim == 2 and cap.frame.dtype in (np.uint8, np.uint16)
        for key in ("exposure_ms", "gain", "timestamp_utc", "frame_count"):
            assert key in cap.metadata, key
        assert cap.metadata["frame_count"] == 1
        assert cap.metadata["timestamp_utc"].endswith("Z")
        assert cam.identity()["type"] == kind
        assert (cap.truth is not None) == (kind == "virtual")
    with pytest.raises(CameraError, match="closed"):
        cam.capture()


@pytest.mark.parametrize("kind", ["virtual", "folder", "opencv"])
def test_every_camera_takes_what_the_runner_uses(kind, tmp_path, rng):
    """The members the runner and ``ocfn run`` use beyond capture(): the calibration, and the
    capture options ``seed`` and ``pose`` (a seeded frame is reproduced; a real camera ignores
    both)."""
    from inspection.runner import seeded_capture
    from ocfn.calibration import Calibration

    if kind == "virtual":
        spec = {"type": "virtual", "scene": "calibration-board", "seed": 2}
    elif kind == "folder":
        _write_frames(tmp_path, ["a.png", "b.png", "c.png"], rng)
        spec = {"type": "folder", "path": str(tmp_path)}
    else:
        spec = {"type": "opencv", "device": str(_video(tmp_path / "clip.avi"))}
    with open_camera(spec) as cam:
        assert isinstance(cam, Camera)
        if kind == "virtual":
            assert isinstance(cam.calibration, Calibration)
        else:
            assert cam.calibration is None
        first = seeded_capture(cam, 11, pose=0)
        again = cam.capture(seed=11, pose=0)
        other = cam.capture(seed=12, pose=None)
    assert first.frame.ndim == 2 and first.metadata["frame_count"] == 1
    assert other.metadata["frame_count"] == 3
    if kind == "virtual":  # the seed draws the noise, the pose the board's placement
        assert np.array_equal(first.frame, again.frame)
        assert not np.array_equal(first.frame, other.frame)
