"""``open_camera``: build a camera from a recipe's ``[rig.camera]`` table."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from inspection.cameras.base import Camera
from inspection.errors import CameraError

#: keys each camera type accepts (besides ``type``)
_KEYS: dict[str, tuple[str, ...]] = {
    "virtual": ("scene", "seed", "exposure_ms", "gain", "focus_mm", "pose", "vary"),
    "opencv": ("device", "exposure_ms", "gain", "average", "bit_depth"),
    "folder": ("path", "pattern", "loop"),
}


def _resolve(value: str, base_dir: Path | None) -> Path:
    path = Path(value).expanduser()
    return path if path.is_absolute() or base_dir is None else Path(base_dir) / path


def open_camera(spec: dict[str, Any], *, stage: Any = None,
                base_dir: str | Path | None = None) -> Camera:
    """Create the camera a ``[rig.camera]`` table describes.

    Examples of ``spec``: ``{"type": "virtual", "scene": "resolution-target", "seed": 1}``,
    ``{"type": "opencv", "device": 0, "average": 4}``, ``{"type": "folder", "path": "frames"}``.
    ``stage`` is handed to the virtual rig (stage-carried targets read ``stage.position()``);
    relative paths (a scene file, a replay folder) are taken relative to ``base_dir``.

    Raises
    ------
    CameraError
        Unknown type or key, or a value the camera rejects (the message names it).
    """
    if not isinstance(spec, dict):
        raise CameraError(f"[rig.camera] must be a table, got {type(spec).__name__}")
    kind = spec.get("type")
    if kind not in _KEYS:
        raise CameraError(f"[rig.camera] type must be one of {sorted(_KEYS)}, got {kind!r}")
    unknown = sorted(set(spec) - set(_KEYS[kind]) - {"type"})
    if unknown:
        raise CameraError(f"[rig.camera] unknown key(s) for type {kind!r}: {', '.join(unknown)}; "
                          f"allowed: {', '.join(_KEYS[kind])}")
    options = {k: v for k, v in spec.items() if k != "type"}
    base = Path(base_dir) if base_dir is not None else None
    if kind == "virtual":
        from inspection.cameras.virtual import SCENE_NAMES, VirtualRig

        scene = options.pop("scene", "resolution-target")
        if not isinstance(scene, str):
            raise CameraError(f"[rig.camera] scene must be a name or a path, got {scene!r}")
        if scene not in SCENE_NAMES:
            scene = _resolve(scene, base)
        for key in ("exposure_ms", "gain", "focus_mm"):
            if key in options and not isinstance(options[key], int | float):
                raise CameraError(f"[rig.camera] {key} must be a number, got {options[key]!r}")
        if "vary" in options and not isinstance(options["vary"], dict):
            raise CameraError(f"[rig.camera] vary must be a table of dotted keys, got "
                              f"{options['vary']!r}")
        for key in ("seed", "pose"):
            if key in options and (isinstance(options[key], bool)
                                   or not isinstance(options[key], int)):
                raise CameraError(f"[rig.camera] {key} must be an integer, got {options[key]!r}")
        return VirtualRig(scene, stage=stage, **options)
    if kind == "opencv":
        from inspection.cameras.opencv import OpenCVCamera

        return OpenCVCamera(options.pop("device", 0), **options)
    from inspection.cameras.folder import FolderCamera

    if not isinstance(options.get("path"), str):
        raise CameraError(f"[rig.camera] folder cameras need path = \"...\", got "
                          f"{options.get('path')!r}")
    return FolderCamera(_resolve(options.pop("path"), base), **options)
