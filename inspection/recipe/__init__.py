"""Inspection recipes: TOML files parsed into frozen specifications, validated all at once.

A recipe names its ``kind`` and carries one protocol table of that kind, a ``[rig]`` (camera,
stage, calibration), ``[ocfn]`` pipeline options and ``[acceptance]`` criteria::

    name = "resolution-30um"
    kind = "stage_sweep"            # | "card_depth" | "single_shot" | "calibration_capture"

    [rig]
    calibration = "from-camera"     # or a calibration JSON file, relative to the recipe
    [rig.camera]
    type = "virtual"                # | "opencv" | "folder": passed to inspection.cameras
    scene = "resolution-target"
    [rig.stage]
    url = "sim://"                  # or a serial port

    [sweep]
    start_mm = 5.0
    step_um = 30.0
    count = 34

    [acceptance]
    slope = { within = [0.98, 1.02], unit = "1" }

Every problem is collected before anything is raised: :class:`~inspection.errors.RecipeError`
carries them in ``.problems``, each naming the file, the key and what was expected. Each
section's keys, types, defaults and bounds are declared once, on the classes of
:mod:`~inspection.recipe.specs` (the camera types in :mod:`~inspection.recipe.camera`, the
pipeline's in ``ocfn``). The full grammar is in ``docs/recipes.md``.

Modules: ``fields`` (the schema machinery), ``specs`` (the specifications), ``camera``,
``rig``, ``options`` (``[ocfn]``), ``protocols`` (the kinds' tables), ``criteria``
(``[acceptance]``), ``parse`` (:func:`load_recipe`, :func:`parse_recipe`).
"""

from inspection.recipe.criteria import CRITERIA
from inspection.recipe.parse import load_recipe, parse_recipe
from inspection.recipe.specs import (
    KINDS,
    CaptureSpec,
    CardSpec,
    Criterion,
    GridSpec,
    NamedRegion,
    Recipe,
    RigSpec,
    ShotSpec,
    StageSpec,
    SweepSpec,
)

__all__ = [
    "CRITERIA", "KINDS", "CaptureSpec", "CardSpec", "Criterion", "GridSpec", "NamedRegion",
    "Recipe", "RigSpec", "ShotSpec", "StageSpec", "SweepSpec", "load_recipe", "parse_recipe",
]
