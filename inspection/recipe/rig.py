"""The ``[rig]`` table: camera, stage and calibration."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from inspection.recipe.camera import check_camera
from inspection.recipe.fields import Checker, build, read_fields, show
from inspection.recipe.specs import RigSpec, StageSpec


def read_rig(check: Checker, data: dict[str, Any], source: Path,
             check_paths: bool) -> RigSpec | None:
    """The recipe's rig; relative files resolve against the recipe's folder."""
    rig = check.table(data, "rig", "", required=True)
    check.unknown(rig, "rig", ("camera", "stage", "calibration"))
    camera = check.table(rig, "camera", "rig", required="rig" in data)
    if camera:
        ctype = check_camera(check, camera)
        folder = camera.get("path")
        if ctype == "folder" and isinstance(folder, str):
            resolved = (source.parent / folder).resolve()
            if check_paths and not resolved.is_dir():
                check.problem("rig.camera.path", f"{resolved} is not a folder of frames")
            camera = {**camera, "path": str(resolved)}
    stage = _stage(check, check.table(rig, "stage", "rig"))
    calibration: str | Path = check.value(rig, "calibration", "rig", "string") or "from-camera"
    if calibration != "from-camera":
        resolved = (source.parent / calibration).resolve()
        if check_paths and not resolved.is_file():
            check.problem("rig.calibration", f"{resolved} does not exist (expected a calibration "
                                             f"JSON file or \"from-camera\")")
        calibration = resolved
    elif camera.get("type") not in (None, "virtual"):
        check.problem("rig.calibration", "\"from-camera\" needs a virtual camera; give a "
                                         "calibration file for a real or folder camera")
    if not camera:
        return None
    return RigSpec(camera=dict(camera), stage=stage, calibration=calibration)


def _stage(check: Checker, table: dict[str, Any]) -> StageSpec | None:
    if not table:
        return None
    values = read_fields(check, table, "rig.stage", StageSpec, custom=("travel_mm",))
    if isinstance(values.get("actuator"), str):
        _actuator(check, values)
    travel = table.get("travel_mm")
    if travel is not None:
        if (not isinstance(travel, list) or len(travel) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool)
                           and math.isfinite(v) for v in travel)
                or travel[0] >= travel[1]):
            check.problem("rig.stage.travel_mm", f"expected [min, max] in mm, finite, "
                                                 f"min < max, got {show(travel)}")
        else:
            values["travel_mm"] = (float(travel[0]), float(travel[1]))
    stage: StageSpec | None = build(check, "rig.stage", StageSpec, values)
    return stage


def _actuator(check: Checker, values: dict[str, Any]) -> None:
    """``actuator``: a profile :func:`stage.units.get_actuator` knows (any case), kept by its
    own name, so that the dry run checks the moves against that actuator's travel."""
    import difflib

    from stage.units import ACTUATORS

    given = values["actuator"]
    if given.upper() in ACTUATORS:
        values["actuator"] = given.upper()
        return
    close = difflib.get_close_matches(given.upper(), list(ACTUATORS), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    check.problem("rig.stage.actuator", f"{given!r} is not one of: {', '.join(ACTUATORS)}{hint}",
                  expected=f"one of: {', '.join(ACTUATORS)}", value=given)
    del values["actuator"]
