"""Scenes of the virtual rig, described in TOML data files.

A scene file (``inspection/scenes/<name>.toml``, or any path) holds::

    name = "cards"
    description = "..."
    seed = 7                          # textures are generated from it: same scene, same object
    [lighting]                        # optional: Lambertian illumination
    ambient = 0.35                    # fraction of the light that is diffuse (all directions)
    direction = [0.3, -0.5, -1.0]     # towards the lamp, rig frame (Y down, Z away)
    [[objects]]
    name = "card-8"                   # unique
    label = "8"                       # what the ground-truth label map calls it (default: name)
    shape = "rectangle"               # or "ellipsoid"
    center_mm = [x, y, z]             # rig frame (left camera: X right, Y down, Z forward)
    size_mm = [w, h]                  # rectangle; an ellipsoid has radii_mm = [a, b, c]
    rotation_deg = [rx, ry, rz]       # applied about X, then Y, then Z
    texture = { kind = "card", rank = "8" }
    stage = { depth_at_reference_mm = 212.5, reference_position_mm = 0.0 }   # optional
    [[poses]]                         # optional: successive captures move one object
    object = "board"
    center_mm = [...]
    rotation_deg = [...]

Texture kinds: ``paper`` (albedo, grain), ``noise`` (albedo, contrast, scale_mm), ``natural``
(albedo, contrast, finest_mm, octaves: a 1/f print with natural images' statistics), ``chessboard``
(cols, rows, square_mm, margin_mm, speckle, speckle_mm), ``charuco`` (cols, rows, square_mm,
marker_mm, margin_mm, dictionary), ``card`` (rank), ``text`` (text).
Every kind takes ``texel_mm`` (sampling on the surface).

A recipe varies a scene without copying it with ``vary`` (dotted keys, values replace the file's)::

    [rig.camera.vary]
    "sheet.rotation_deg" = [0.0, 20.0, 0.0]      # <object>.<key>[.<sub-key>]
    "panel.stage.depth_at_reference_mm" = 230.0
    "lighting.ambient" = 0.5                      # or lighting.<key>, seed
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from inspection.errors import CameraError

SCENE_NAMES = ("resolution-target", "cards", "inclined-sheet", "plaster-busts",
               "calibration-board", "charuco-board", "veil-target")
_SHAPES = ("rectangle", "ellipsoid")
_OBJECT_KEYS = ("name", "label", "shape", "center_mm", "size_mm", "radii_mm", "rotation_deg",
                "texture", "stage")
_TOP_KEYS = ("name", "description", "seed", "lighting", "objects", "poses")
_TEXTURES = ("paper", "noise", "natural", "chessboard", "charuco", "card", "text")


@dataclass(frozen=True)
class StageMount:
    """An object carried by the stage: ``z = depth_at_reference_mm + (pos − reference)``."""

    depth_at_reference_mm: float
    reference_position_mm: float = 0.0


@dataclass(frozen=True)
class ObjectSpec:
    """One surface of a scene, as the file describes it."""

    name: str
    label: str
    shape: str
    center_mm: tuple[float, float, float]
    extent_mm: tuple[float, ...]  # (w, h) of a rectangle, (a, b, c) radii of an ellipsoid
    rotation_deg: tuple[float, float, float]
    texture: dict[str, Any]
    stage: StageMount | None = None


@dataclass(frozen=True)
class Pose:
    """Where one object is for one capture (calibration boards)."""

    object: str
    center_mm: tuple[float, float, float]
    rotation_deg: tuple[float, float, float]


@dataclass(frozen=True)
class Scene:
    """A whole scene: objects, lighting and optional per-capture poses."""

    name: str
    description: str
    seed: int
    objects: tuple[ObjectSpec, ...]
    ambient: float = 0.35
    light_direction: tuple[float, float, float] = (0.25, -0.45, -1.0)
    poses: tuple[Pose, ...] = field(default=())
    source: str = "<scene>"

    def object(self, name: str) -> ObjectSpec:
        """The object called ``name``."""
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise CameraError(f"scene {self.name!r} has no object {name!r}")

    @property
    def stage_mounted(self) -> bool:
        """Whether any object rides on the stage."""
        return any(obj.stage is not None for obj in self.objects)


def rotation_matrix(rotation_deg: tuple[float, float, float]) -> np.ndarray:
    """``Rz @ Ry @ Rx`` for angles in degrees (X first): columns are the object's axes."""
    rx, ry, rz = (math.radians(a) for a in rotation_deg)
    cx, sx, cy, sy, cz, sz = (math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry),
                              math.cos(rz), math.sin(rz))
    mx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    my = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    mz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return mz @ my @ mx


def _vector(value: Any, n: int, where: str) -> tuple[float, ...]:
    if (not isinstance(value, list | tuple) or len(value) != n
            or not all(isinstance(v, int | float) and math.isfinite(v) for v in value)):
        raise CameraError(f"{where}: expected a list of {n} finite numbers, got {value!r}")
    return tuple(float(v) for v in value)


def _parse_object(raw: Any, where: str) -> ObjectSpec:
    if not isinstance(raw, dict):
        raise CameraError(f"{where}: expected a table, got {type(raw).__name__}")
    name = raw.get("name")
    if not isinstance(name, str) or not name:
        raise CameraError(f"{where}.name: expected a non-empty string, got {name!r}")
    where = f"{where} ({name})"
    unknown = sorted(set(raw) - set(_OBJECT_KEYS))
    if unknown:
        raise CameraError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: "
                          f"{', '.join(_OBJECT_KEYS)}")
    shape = raw.get("shape", "rectangle")
    if shape not in _SHAPES:
        raise CameraError(f"{where}.shape: expected one of {_SHAPES}, got {shape!r}")
    centre = _vector(raw.get("center_mm"), 3, f"{where}.center_mm")
    if shape == "rectangle":
        extent = _vector(raw.get("size_mm"), 2, f"{where}.size_mm")
    else:
        extent = _vector(raw.get("radii_mm"), 3, f"{where}.radii_mm")
    if not all(e > 0 for e in extent):
        raise CameraError(f"{where}: sizes must be > 0 mm, got {list(extent)}")
    rotation = _vector(raw.get("rotation_deg", [0, 0, 0]), 3, f"{where}.rotation_deg")
    texture = raw.get("texture", {"kind": "paper"})
    if not isinstance(texture, dict) or texture.get("kind") not in _TEXTURES:
        raise CameraError(f"{where}.texture.kind: expected one of {_TEXTURES}, got "
                          f"{texture.get('kind') if isinstance(texture, dict) else texture!r}")
    stage = None
    if "stage" in raw:
        st = raw["stage"]
        if not isinstance(st, dict) or "depth_at_reference_mm" not in st:
            raise CameraError(f"{where}.stage: expected a table with depth_at_reference_mm")
        stage = StageMount(float(st["depth_at_reference_mm"]),
                           float(st.get("reference_position_mm", 0.0)))
    label = raw.get("label", name)
    return ObjectSpec(name, str(label), shape, centre, extent, rotation, dict(texture), stage)


def parse_scene(data: dict[str, Any], *, source: str = "<scene>") -> Scene:
    """Validate a scene table (as read from TOML) into a :class:`Scene`."""
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise CameraError(f"{source}: 'name' must be a non-empty string, got {name!r}")
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise CameraError(f"{source}: unknown key(s) {', '.join(unknown)}; allowed: "
                          f"{', '.join(_TOP_KEYS)}")
    raw_objects = data.get("objects")
    if not isinstance(raw_objects, list) or not raw_objects:
        raise CameraError(f"{source}: 'objects' must be a non-empty array of tables")
    objects = tuple(_parse_object(o, f"{source}: objects[{i}]") for i, o in enumerate(raw_objects))
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise CameraError(f"{source}: object names must be unique, got {names}")
    light = data.get("lighting", {})
    ambient = float(light.get("ambient", 0.35))
    if not 0.0 <= ambient <= 1.0:
        raise CameraError(f"{source}: lighting.ambient must be in [0, 1], got {ambient}")
    direction = _vector(light.get("direction", [0.25, -0.45, -1.0]), 3,
                        f"{source}: lighting.direction")
    poses = []
    for i, raw in enumerate(data.get("poses", [])):
        where = f"{source}: poses[{i}]"
        target = raw.get("object") if isinstance(raw, dict) else None
        if target not in names:
            raise CameraError(f"{where}.object: expected one of {names}, got {target!r}")
        poses.append(Pose(target, _vector(raw.get("center_mm"), 3, f"{where}.center_mm"),
                          _vector(raw.get("rotation_deg", [0, 0, 0]), 3,
                                  f"{where}.rotation_deg")))
    return Scene(name, str(data.get("description", "")), int(data.get("seed", 0)), objects,
                 ambient, direction, tuple(poses), source)


def apply_variations(data: dict[str, Any], vary: dict[str, Any], *, source: str
                     ) -> dict[str, Any]:
    """A copy of a scene table with ``vary``'s dotted keys set (see the module docstring)."""
    import copy

    out = copy.deepcopy(data)
    objects = {o.get("name"): o for o in out.get("objects", []) if isinstance(o, dict)}
    for key, value in vary.items():
        parts = str(key).split(".")
        if parts == ["seed"]:
            out["seed"] = value
            continue
        if parts[0] == "lighting" and len(parts) == 2:
            out.setdefault("lighting", {})[parts[1]] = value
            continue
        if parts[0] not in objects or len(parts) < 2:
            raise CameraError(
                f"{source}: vary key {key!r} must be seed, lighting.<key> or <object>.<key> "
                f"with an object of the scene ({', '.join(map(str, objects))})")
        target = objects[parts[0]]
        for part in parts[1:-1]:
            if not isinstance(target.get(part), dict):
                target[part] = {}
            target = target[part]
        target[parts[-1]] = value
    return out


def load_scene(scene: str | Path, *, vary: dict[str, Any] | None = None) -> Scene:
    """Load a bundled scene by name (``cards``...) or a scene file by path.

    ``vary`` maps dotted keys to values that replace the file's (``"sheet.rotation_deg"``,
    ``"lighting.ambient"``, ``"seed"``); the result is validated like the file itself.
    """
    if isinstance(scene, str) and scene in SCENE_NAMES:
        ref = resources.files("inspection.scenes").joinpath(f"{scene}.toml")
        text, source = ref.read_text(encoding="utf-8"), f"scene {scene!r}"
    else:
        path = Path(scene)
        if path.suffix != ".toml" or not path.is_file():
            raise CameraError(
                f"scene {str(scene)!r} is neither a bundled scene ({', '.join(SCENE_NAMES)}) "
                "nor an existing .toml file"
            )
        text, source = path.read_text(encoding="utf-8"), str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CameraError(f"{source}: not valid TOML: {exc}") from exc
    if vary:
        if not isinstance(vary, dict):
            raise CameraError(f"{source}: vary must be a table, got {type(vary).__name__}")
        data = apply_variations(data, vary, source=source)
        source = f"{source} (varied)"
    return parse_scene(data, source=source)
