"""The virtual rig's calibration-board frames and OpenCV's stereo sample, for the tests here."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import pytest

from inspection.cameras import VirtualRig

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


@pytest.fixture(scope="module")
def charuco_frames():
    rig = VirtualRig("charuco-board", seed=4)
    return rig, [(f"pose{p:02d}.png", rig.capture(pose=p).frame) for p in POSES]


@pytest.fixture(scope="module")
def opencv_sample():
    """``benchmarks/opencv_stereo_sample.py`` as a module and the sample's folder (skips where
    the sample is not installed)."""
    path = Path(__file__).resolve().parents[3] / "benchmarks" / "opencv_stereo_sample.py"
    spec = importlib.util.spec_from_file_location("opencv_stereo_sample", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    folder = module.locate()
    if folder is None:
        pytest.skip("OpenCV's stereo sample is not installed (scripts/setup extracts it)")
    return module, folder
