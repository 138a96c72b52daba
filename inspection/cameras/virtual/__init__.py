"""The virtual binocular metalens rig: geometry, optics, sensor, scenes and the renderer."""

from inspection.cameras.virtual.geometry import RigGeometry, default_geometry
from inspection.cameras.virtual.rig import VirtualRig
from inspection.cameras.virtual.scene import SCENE_NAMES, Scene, load_scene, parse_scene
from inspection.cameras.virtual.sensor import SensorModel

__all__ = ["SCENE_NAMES", "RigGeometry", "Scene", "SensorModel", "VirtualRig",
           "default_geometry", "load_scene", "parse_scene"]
