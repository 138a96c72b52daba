"""Cameras: one small interface over a real camera, a replay folder and the virtual rig."""

from inspection.cameras.base import Camera, CameraBase, Capture, GroundTruth
from inspection.cameras.factory import open_camera
from inspection.cameras.folder import FolderCamera
from inspection.cameras.opencv import OpenCVCamera
from inspection.cameras.virtual import VirtualRig

__all__ = ["Camera", "CameraBase", "Capture", "FolderCamera", "GroundTruth", "OpenCVCamera",
           "VirtualRig", "open_camera"]
