"""``ocfn run --dry-run``: a recipe checked and its plan walked without hardware.

Parsing has already refused every malformed key (the pipeline options and the camera table
included); the dry run then checks what needs the rig's numbers: every move against the stage
travel, the frame size against the calibration, and the disk space under ``--out``.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import exitcodes
from inspection.recipe import Recipe, load_recipe


def dry_run_recipe(path: Path, *, out: Path) -> int:
    """Validate a recipe and walk its plan without hardware; prints the findings.

    ``out`` is the folder the run folders would go to (``--out``): its free space and
    permissions are checked. Returns 0 when the run could start, 1 when it could not; a
    malformed recipe raises :class:`~inspection.errors.RecipeError` (exit 2).
    """
    from inspection.plans import dry_run, plan_for

    recipe = load_recipe(path)
    notes: list[str] = []
    travel = stage_travel(recipe)
    frame_size, view_size = _frame_size(recipe, notes)
    calib_size = frame_size
    if recipe.rig.calibration != "from-camera":
        from ocfn.calibration import load_calibration

        calibration = load_calibration(recipe.rig.calibration)
        calib_size = tuple(calibration.raw_size)
        view_size = tuple(calibration.left.roi[2:])
    width, height = frame_size or calib_size or (3072, 1300)
    vw, vh = view_size or (1200, 1200)
    probe = Path(out).absolute()
    while not probe.exists() and probe != probe.parent:  # where --out would be created
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if not probe.is_dir():
        notes.append(f"problem: --out {out}: {probe} is a file, not a folder (the run folders "
                     f"go inside --out)")
    elif not os.access(probe, os.W_OK):
        notes.append(f"problem: {out} is not writable (checked at {probe})")
    report = dry_run(plan_for(recipe), travel_mm=travel, frame_size=frame_size,
                     calibration_size=calib_size, bytes_per_frame=int(width * height * 2.02),
                     bytes_per_step=int(vw * vh * 4 * 3 + 16384), disk_free_bytes=free)
    print(f"{path}: {recipe.kind} {recipe.name!r}")
    print(f"output: {out} (free space checked at {probe})")
    if travel is not None:
        print(f"stage travel: {travel[0]:g} .. {travel[1]:g} mm")
    *lines, _ = report.lines()  # its last line counts the plan's problems only
    problems = len(report.problems) + sum(n.startswith("problem") for n in notes)
    for line in notes + lines:
        print(line)
    print(f"dry run: {problems} problem(s)" if problems else "dry run: OK")
    return exitcodes.FAIL if problems else exitcodes.OK


def stage_travel(recipe: Recipe) -> tuple[float, float] | None:
    """The stage travel a recipe allows, mm: its ``travel_mm``, else the actuator's."""
    spec = recipe.rig.stage
    if spec is None:
        return None
    if spec.travel_mm is not None:
        return spec.travel_mm
    from stage.units import ACTUATORS

    profile = ACTUATORS.get(spec.actuator)
    return None if profile is None else (0.0, float(profile.travel_mm))


def _frame_size(recipe: Recipe, notes: list[str]) -> tuple[Any, Any]:
    """(raw frame size, view size) of the recipe's camera, found without hardware."""
    spec = recipe.rig.camera
    if spec.get("type") == "virtual":
        from inspection.cameras import open_camera

        camera = open_camera(spec, stage=None, base_dir=recipe.source.parent)
        try:
            cal = camera.calibration
            return tuple(cal.raw_size), tuple(cal.left.roi[2:])
        finally:
            camera.close()
    if spec.get("type") == "folder":
        from inspection.store import read_frame

        folder = Path(spec["path"])
        files = sorted(p for p in folder.iterdir()
                       if p.suffix.lower() in (".png", ".tif", ".tiff"))
        if not files:
            notes.append(f"problem: {folder} holds no frames (.png, .tif)")
            return None, None
        image = read_frame(files[0])
        return (image.shape[1], image.shape[0]), None
    notes.append("note: an OpenCV camera's frame size is only known once it is opened")
    return None, None
