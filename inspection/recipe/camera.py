"""The ``[rig.camera]`` table: the keys and types of each camera type, declared once.

The recipe checks a camera table with :func:`check_camera` while it is parsed, and
:func:`inspection.cameras.open_camera` checks it the same way before it builds the camera, so
a dry run refuses every key or value the real run would refuse. ``None`` means "not given":
the camera's own constructor holds the defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from inspection.recipe.fields import Checker, Rule, join, read_fields, rule, show

_SEED = rule(lo=0)
_EXPOSURE = rule(lo=0.0, lo_open=True)


@dataclass(frozen=True)
class VirtualCameraSpec:
    """The virtual rig (:class:`inspection.cameras.VirtualRig`)."""

    scene: str | None = field(default=None, metadata=rule(required=True))  # name or TOML file
    seed: int | None = field(default=None, metadata=_SEED)
    exposure_ms: float | None = field(default=None, metadata=_EXPOSURE)
    gain: float | None = field(default=None, metadata=_EXPOSURE)
    focus_mm: float | None = None
    pose: int | None = None
    vary: dict[str, Any] | None = None  # [rig.camera.vary]: dotted scene keys


@dataclass(frozen=True)
class OpenCVCameraSpec:
    """A real camera through OpenCV (:class:`inspection.cameras.OpenCVCamera`)."""

    device: int | str | None = None  # read by check_camera: an index or a path
    exposure_ms: float | None = field(default=None, metadata=_EXPOSURE)
    gain: float | None = None
    average: int | None = field(default=None, metadata=rule(lo=1))
    bit_depth: int | None = field(default=None, metadata=rule(choices=(8, 16)))


@dataclass(frozen=True)
class FolderCameraSpec:
    """Frames replayed from a folder (:class:`inspection.cameras.FolderCamera`)."""

    path: str
    pattern: str | None = None
    loop: bool | None = None


CAMERA_SPECS: dict[str, type] = {
    "virtual": VirtualCameraSpec,
    "opencv": OpenCVCameraSpec,
    "folder": FolderCameraSpec,
}
CAMERA_TYPES = tuple(CAMERA_SPECS)


def check_camera(check: Checker, camera: dict[str, Any], where: str = "rig.camera", *,
                 lenient: bool = False) -> str | None:
    """Check a camera table against its type's declaration; returns the type (None if bad).

    Every problem is recorded in ``check`` under ``where.KEY``. ``lenient`` does not insist on
    the keys only a recipe must give (a virtual camera's ``scene``).
    """
    ctype = check.value(camera, "type", where, "string", required=True,
                        check=Rule(choices=CAMERA_TYPES))
    if ctype not in CAMERA_SPECS:
        return None
    read_fields(check, camera, where, CAMERA_SPECS[ctype], custom=("device",), extra=("type",),
                lenient=lenient)
    device = camera.get("device", 0)
    if ctype == "opencv" and (isinstance(device, bool) or not isinstance(device, int | str)):
        check.problem(join(where, "device"), f"expected an index or a path, got {show(device)}",
                      expected="an index or a path", value=device)
    return str(ctype)


__all__ = ["CAMERA_SPECS", "CAMERA_TYPES", "FolderCameraSpec", "OpenCVCameraSpec",
           "VirtualCameraSpec", "check_camera"]
