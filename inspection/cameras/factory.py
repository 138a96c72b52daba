"""``open_camera``: build a camera from a recipe's ``[rig.camera]`` table."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from inspection.cameras.base import Camera
from inspection.errors import CameraError
from inspection.recipe.camera import CAMERA_TYPES, check_camera
from inspection.recipe.fields import Checker, Problem


def _resolve(value: str, base_dir: Path | None) -> Path:
    path = Path(value).expanduser()
    return path if path.is_absolute() or base_dir is None else Path(base_dir) / path


def _message(problem: Problem, kind: Any) -> str:
    """One problem of :func:`inspection.recipe.camera.check_camera` as the camera says it."""
    key = problem.key.rpartition(".")[2]
    if problem.expected is None:
        return f"{key}: {problem.message}"
    if problem.value is None:  # a required key is missing
        return f"{kind} cameras need {key} (expected {problem.expected})"
    return f"{key} must be {problem.expected}, got {problem.value!r}"


def open_camera(spec: dict[str, Any], *, stage: Any = None,
                base_dir: str | Path | None = None) -> Camera:
    """Create the camera a ``[rig.camera]`` table describes.

    Examples of ``spec``: ``{"type": "virtual", "scene": "resolution-target", "seed": 1}``,
    ``{"type": "opencv", "device": 0, "average": 4}``, ``{"type": "folder", "path": "frames"}``.
    The keys and types of each camera type are those of :mod:`inspection.recipe.camera`
    (a recipe is checked against the same declaration when it is parsed).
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
    if kind not in CAMERA_TYPES:
        raise CameraError(f"[rig.camera] type must be one of {sorted(CAMERA_TYPES)}, got "
                          f"{kind!r}")
    check = Checker("")
    check_camera(check, spec, lenient=True)
    if check.found:
        raise CameraError("[rig.camera] " + "; ".join(_message(p, kind) for p in check.found))
    options = {k: v for k, v in spec.items() if k != "type"}
    base = Path(base_dir) if base_dir is not None else None
    if kind == "virtual":
        from inspection.cameras.virtual import SCENE_NAMES, VirtualRig

        scene = options.get("scene")
        if scene is not None and scene not in SCENE_NAMES:
            options["scene"] = _resolve(scene, base)
        return VirtualRig(stage=stage, **options)
    if kind == "opencv":
        from inspection.cameras.opencv import OpenCVCamera

        return OpenCVCamera(**options)
    from inspection.cameras.folder import FolderCamera

    return FolderCamera(_resolve(options.pop("path"), base), **options)
