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
carries them in ``.problems``, each naming the file, the key and what was expected.
The full grammar is in ``docs/recipes.md``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from inspection.errors import RecipeError
from runformat import KINDS  # the list of kinds is the run folder's (manifest and analysis)

#: the protocol table each kind requires
PROTOCOL_TABLE = {
    "stage_sweep": "sweep",
    "card_depth": "cards",
    "single_shot": "shot",
    "calibration_capture": "capture",
}
CAMERA_TYPES = ("virtual", "opencv", "folder")
MEASURE_ON = ("fused", "stereo")

#: acceptance criteria each kind can judge: name -> (unit, description)
CRITERIA: dict[str, dict[str, tuple[str, str]]] = {
    "stage_sweep": {
        "slope": ("1", "step response slope (measured / commanded displacement)"),
        "offset_um": ("um", "step response offset"),
        "r2": ("1", "coefficient of determination of the linear fit"),
        "residual_rms_um": ("um", "RMS residual of the linear fit"),
        "max_deviation_um": ("um", "largest deviation from the linear fit"),
        "resolved_fraction": ("1", "fraction of steps resolved from the one before"),
        "smallest_resolved_step_um": ("um", "smallest commanded step resolved"),
        "repeatability_um": ("um", "repeatability (std of the step depth across frames)"),
    },
    "card_depth": {
        "max_error_pct": ("%", "largest card depth error"),
        "max_error_mm": ("mm", "largest card depth error"),
        "max_flatness_um": ("um", "largest card flatness (peak-to-valley)"),
        "cards_found": ("1", "number of cards matched to a nominal depth"),
    },
    "single_shot": {
        "valid_fraction": ("1", "fraction of pixels with a depth"),
        "max_flatness_um": ("um", "largest region flatness (peak-to-valley)"),
    },
    "calibration_capture": {
        "frames_captured": ("1", "number of calibration frames captured"),
        "rms_reprojection_px": ("px", "overall RMS reprojection error"),
    },
}
#: decision rules of ``[acceptance] decision_rule`` (inspection.analysis.budget.RULES)
DECISION_RULES = ("guarded", "simple")
UNIT_ALIASES = {"µm": "um", "μm": "um", "percent": "%", "": "1"}
OCFN_KEYS = ("mono", "fusion", "depth_range_mm", "min_region_px", "refine")


@dataclass(frozen=True)
class StageSpec:
    """The stage a recipe drives: a URL for :func:`stage.open_stage` and its options."""

    url: str
    actuator: str = "Z925"
    home: bool = True
    travel_mm: tuple[float, float] | None = None


@dataclass(frozen=True)
class RigSpec:
    """Camera table (for :func:`inspection.cameras.open_camera`), stage and calibration."""

    camera: dict[str, Any]
    stage: StageSpec | None
    calibration: str | Path  # "from-camera" or a resolved file path


@dataclass(frozen=True)
class NamedRegion:
    """A rectangle in the rectified left view, px: ``(x, y, w, h)``."""

    name: str
    box_px: tuple[int, int, int, int]


@dataclass(frozen=True)
class GridSpec:
    """A rows x cols grid of plane-fit regions inside ``box_px`` (``None``: found at step 0)."""

    box_px: tuple[int, int, int, int] | None = None
    rows: int = 4
    cols: int = 4
    margin: float = 0.1
    robust: bool = True
    trim_sigma: float = 0.0


@dataclass(frozen=True)
class SweepSpec:
    """A stage sweep: ``count`` positions from ``start_mm`` in ``step_um`` increments."""

    start_mm: float
    step_um: float
    count: int
    settle_s: float = 0.2
    frames_per_step: int = 1
    regions: GridSpec = field(default_factory=GridSpec)
    measure_on: str = "fused"
    test: str = "welch"

    def positions_mm(self) -> list[float]:
        """Commanded absolute positions, mm (rounded to the stage's 0.1 nm resolution)."""
        return [round(self.start_mm + i * self.step_um / 1000.0, 7) for i in range(self.count)]


@dataclass(frozen=True)
class CardSpec:
    """Card depth: nominal depths by label, a tolerance, optional fixed regions."""

    nominal_mm: tuple[tuple[str, float], ...]
    tolerance_pct: float = 1.0
    frames: int = 1
    regions: tuple[NamedRegion, ...] = ()
    robust: bool = True
    min_area_px: int = 2000
    measure_on: str = "fused"
    trim_sigma: float = 3.0
    segment: str = "layers"
    segment_factor: int = 4
    segment_tolerance_mm: float = 2.0
    match_window_mm: float = 4.0
    edge_margin_px: float = 0.0


@dataclass(frozen=True)
class ShotSpec:
    """A single shot: frames to capture and (optional) regions to fit planes to."""

    frames: int = 1
    regions: tuple[NamedRegion, ...] = ()
    robust: bool = True
    measure_on: str = "fused"
    trim_sigma: float = 3.0


@dataclass(frozen=True)
class CaptureSpec:
    """Calibration capture: board poses to capture and the board geometry."""

    poses: int = 12
    board: tuple[int, int] = (9, 6)
    square_mm: float = 5.0


@dataclass(frozen=True)
class Criterion:
    """One acceptance criterion: ``measured <= limit``, ``>= limit`` or ``within [lo, hi]``."""

    name: str
    comparison: str  # "<=" | ">=" | "within"
    limit: float | tuple[float, float]
    unit: str
    description: str


@dataclass(frozen=True)
class Recipe:
    """A parsed, validated recipe."""

    name: str
    kind: str
    source: Path
    text: str
    rig: RigSpec
    protocol: SweepSpec | CardSpec | ShotSpec | CaptureSpec
    ocfn: dict[str, Any]
    acceptance: tuple[Criterion, ...] = ()
    description: str = ""
    #: how criteria are judged with their U: "guarded" (ISO 14253-1) or "simple" acceptance
    decision_rule: str = "guarded"
    operator: str | None = None

    def camera_seed(self) -> int:
        """The camera's base seed (0 when the camera table names none)."""
        seed = self.rig.camera.get("seed", 0)
        return int(seed) if isinstance(seed, int) else 0


class _Checker:
    """Reads typed values out of TOML tables, collecting every problem with file and key."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.problems: list[str] = []

    def problem(self, key: str, message: str) -> None:
        self.problems.append(f"{self.source}: {key}: {message}")

    def table(self, parent: dict, key: str, where: str, *, required: bool = False) -> dict:
        value = parent.get(key)
        if value is None:
            if required:
                self.problem(_join(where, key), "missing table (expected a [section])")
            return {}
        if not isinstance(value, dict):
            self.problem(_join(where, key), f"expected a table, got {_show(value)}")
            return {}
        return value

    def unknown(self, table: dict, where: str, allowed: tuple[str, ...]) -> None:
        for key in table:
            if key not in allowed:
                self.problem(
                    _join(where, key), f"unknown key (expected one of: {', '.join(allowed)})"
                )

    def number(self, table, key, where, default=None, *, required=False, lo=None, hi=None,
               lo_open=False):
        value = table.get(key, default)
        full = _join(where, key)
        if value is None:
            if required:
                self.problem(full, "missing (expected a number)")
            return default
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.problem(full, f"expected a number, got {_show(value)}")
            return default
        value = float(value)
        if not math.isfinite(value):
            self.problem(full, f"{value!r} is not a finite number")
            return default
        if lo is not None and (value <= lo if lo_open else value < lo):
            self.problem(full, f"{value:g} is out of range (expected {'>' if lo_open else '>='} "
                               f"{lo:g})")
        if hi is not None and value > hi:
            self.problem(full, f"{value:g} is out of range (expected <= {hi:g})")
        return value

    def integer(self, table, key, where, default=None, *, required=False, lo=None, hi=None):
        value = table.get(key, default)
        full = _join(where, key)
        if value is None:
            if required:
                self.problem(full, "missing (expected an integer)")
            return default
        if isinstance(value, bool) or not isinstance(value, int):
            self.problem(full, f"expected an integer, got {_show(value)}")
            return default
        if lo is not None and value < lo:
            self.problem(full, f"{value} is out of range (expected >= {lo})")
        if hi is not None and value > hi:
            self.problem(full, f"{value} is out of range (expected <= {hi})")
        return value

    def string(self, table, key, where, default=None, *, required=False, choices=None):
        value = table.get(key, default)
        full = _join(where, key)
        if value is None:
            if required:
                self.problem(full, "missing (expected a string)")
            return default
        if not isinstance(value, str):
            self.problem(full, f"expected a string, got {_show(value)}")
            return default
        if choices is not None and value not in choices:
            self.problem(full, f"{value!r} is not one of: {', '.join(choices)}")
        return value

    def boolean(self, table, key, where, default):
        value = table.get(key, default)
        if not isinstance(value, bool):
            self.problem(_join(where, key), f"expected true or false, got {_show(value)}")
            return default
        return value

    def box(self, value, key) -> tuple[int, int, int, int] | None:
        if (not isinstance(value, list) or len(value) != 4
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
            self.problem(key, f"expected [x, y, width, height] in px (4 integers), got "
                              f"{_show(value)}")
            return None
        x, y, w, h = value
        if x < 0 or y < 0 or w <= 0 or h <= 0:
            self.problem(key, f"{value} needs x, y >= 0 and width, height > 0 (px)")
            return None
        return (x, y, w, h)

    def regions(self, table: dict, key: str, where: str) -> tuple[NamedRegion, ...]:
        value = table.get(key)
        if value is None:
            return ()
        full = _join(where, key)
        if not isinstance(value, dict):
            self.problem(full, f"expected a table of name = [x, y, w, h], got {_show(value)}")
            return ()
        out = []
        for name, box in value.items():
            parsed = self.box(box, _join(full, name))
            if parsed is not None:
                out.append(NamedRegion(str(name), parsed))
        return tuple(out)


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _show(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def load_recipe(path: str | Path) -> Recipe:
    """Read and validate a recipe file.

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Returns
    -------
    Recipe

    Raises
    ------
    RecipeError
        When the file is missing, is not TOML, or breaks any rule; ``.problems`` lists them all.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecipeError(f"{path}: cannot read the recipe ({exc.strerror})",
                          [f"{path}: cannot read the recipe"]) from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        problem = (f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at line {line}, "
                   f"offset {exc.start}); save the recipe as UTF-8")
        raise RecipeError(problem, [problem]) from None
    return parse_recipe(text, source=path)


def parse_recipe(text: str, *, source: str | Path = "<recipe>",
                 check_paths: bool = True) -> Recipe:
    """Parse and validate recipe text; relative file paths resolve against ``source``'s folder.

    ``check_paths=False`` skips checking that the calibration file and frame folder exist (a
    resumed run uses the copies in its run folder).
    """
    source = Path(source)
    try:  # a UTF-8 byte-order mark (some Windows editors write one) is accepted and ignored
        data = tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        problem = f"{source}: not valid TOML: {exc}"
        raise RecipeError(problem, [problem]) from exc
    check = _Checker(str(source))
    check.unknown(data, "", ("name", "kind", "description", "operator", "rig", "ocfn",
                             "acceptance", *PROTOCOL_TABLE.values()))
    name = check.string(data, "name", "", required=True)
    if name is not None and not name.strip():
        check.problem("name", f"{name!r} is empty (it names the run folder); give a name such "
                              f"as {source.stem!r}")
        name = source.stem
    name = name or source.stem
    if name and any(c in name for c in "/\\ \t"):
        check.problem("name", f"{name!r} must not contain spaces or slashes (it names folders)")
    kind = check.string(data, "kind", "", required=True, choices=KINDS)
    description = check.string(data, "description", "", "")
    operator = check.string(data, "operator", "", None)
    rig = _rig(check, data, source, check_paths)
    ocfn = _ocfn(check, data)
    protocol = None
    if kind in KINDS:
        for other_kind, table in PROTOCOL_TABLE.items():
            if other_kind != kind and table in data:
                check.problem(table, f"belongs to kind {other_kind!r}, not {kind!r}")
        protocol = _PROTOCOLS[kind](check, data)
        if kind == "stage_sweep" and rig is not None and rig.stage is None:
            check.problem("rig.stage", "a stage_sweep needs a [rig.stage] table with a url")
    acceptance = _acceptance(check, data, kind)
    rule = check.string(data.get("acceptance") or {}, "decision_rule", "acceptance", "guarded",
                        choices=DECISION_RULES) if isinstance(data.get("acceptance"), dict) \
        else "guarded"
    if check.problems:
        count = len(check.problems)
        raise RecipeError(
            f"{source}: {count} problem{'s' if count > 1 else ''} in the recipe:\n  "
            + "\n  ".join(check.problems),
            check.problems,
        )
    return Recipe(name=name, kind=kind, source=source, text=text, rig=rig, protocol=protocol,
                  ocfn=ocfn, acceptance=acceptance, description=description, operator=operator,
                  decision_rule=rule or "guarded")


def _rig(check: _Checker, data: dict, source: Path, check_paths: bool) -> RigSpec | None:
    rig = check.table(data, "rig", "", required=True)
    check.unknown(rig, "rig", ("camera", "stage", "calibration"))
    camera = check.table(rig, "camera", "rig", required="rig" in data)
    if camera:
        ctype = check.string(camera, "type", "rig.camera", required=True, choices=CAMERA_TYPES)
        if ctype == "virtual":
            check.string(camera, "scene", "rig.camera", required=True)
            check.integer(camera, "seed", "rig.camera", 0, lo=0)
        elif ctype == "folder":
            folder = check.string(camera, "path", "rig.camera", required=True)
            if folder is not None:
                resolved = (source.parent / folder).resolve()
                if check_paths and not resolved.is_dir():
                    check.problem("rig.camera.path", f"{resolved} is not a folder of frames")
                camera = {**camera, "path": str(resolved)}
        elif ctype == "opencv":
            device = camera.get("device", 0)
            if isinstance(device, bool) or not isinstance(device, int | str):
                check.problem("rig.camera.device", f"expected an index or a path, got "
                                                   f"{_show(device)}")
    stage = None
    stage_table = check.table(rig, "stage", "rig")
    if stage_table:
        check.unknown(stage_table, "rig.stage", ("url", "actuator", "home", "travel_mm"))
        url = check.string(stage_table, "url", "rig.stage", required=True)
        actuator = check.string(stage_table, "actuator", "rig.stage", "Z925")
        home = check.boolean(stage_table, "home", "rig.stage", True)
        travel = stage_table.get("travel_mm")
        if travel is not None:
            if (not isinstance(travel, list) or len(travel) != 2
                    or not all(isinstance(v, int | float) and not isinstance(v, bool)
                               and math.isfinite(v) for v in travel)
                    or travel[0] >= travel[1]):
                check.problem("rig.stage.travel_mm", f"expected [min, max] in mm, finite, "
                                                     f"min < max, got {_show(travel)}")
                travel = None
            else:
                travel = (float(travel[0]), float(travel[1]))
        if url is not None:
            stage = StageSpec(url=url, actuator=actuator or "Z925", home=home, travel_mm=travel)
    calibration: str | Path = check.string(rig, "calibration", "rig", "from-camera")
    if calibration is None:
        calibration = "from-camera"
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


def _ocfn(check: _Checker, data: dict) -> dict[str, Any]:
    table = check.table(data, "ocfn", "")
    allowed = OCFN_KEYS
    nested: dict[str, tuple[str, ...]] = {}
    try:  # the pipeline's own options are the authority once it is installed
        from dataclasses import fields, is_dataclass

        from ocfn.pipeline import PipelineOptions

        defaults = PipelineOptions()
        allowed = tuple(f.name for f in fields(PipelineOptions))
        nested = {f.name: tuple(g.name for g in fields(getattr(defaults, f.name)))
                  for f in fields(PipelineOptions) if is_dataclass(getattr(defaults, f.name))}
    except ImportError:
        pass
    check.unknown(table, "ocfn", allowed)
    options = dict(table)
    for name, keys in nested.items():  # [ocfn.stereo], [ocfn.refinement]: their own fields
        if name in table:
            if isinstance(table[name], dict):
                check.unknown(table[name], f"ocfn.{name}", keys)
            else:
                check.problem(f"ocfn.{name}", f"expected a table, got {_show(table[name])}")
    mono = check.string(table, "mono", "ocfn")
    if mono is not None and mono not in ("guided", "none") and not mono.startswith("onnx:"):
        check.problem("ocfn.mono", f"{mono!r} is not one of: guided, none, onnx:MODEL.onnx")
    check.string(table, "fusion", "ocfn")
    rng = table.get("depth_range_mm")
    if rng is not None:
        if (not isinstance(rng, list) or len(rng) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in rng)
                or not 0 < rng[0] < rng[1] < math.inf):
            check.problem("ocfn.depth_range_mm", f"expected [min, max] in mm with 0 < min < max, "
                                                 f"got {_show(rng)}")
        else:
            options["depth_range_mm"] = (float(rng[0]), float(rng[1]))
    check.integer(table, "min_region_px", "ocfn", lo=1)
    if "refine" in table:
        check.boolean(table, "refine", "ocfn", True)
    return options


def _sweep(check: _Checker, data: dict) -> SweepSpec | None:
    table = check.table(data, "sweep", "", required=True)
    check.unknown(table, "sweep", ("start_mm", "step_um", "count", "settle_s",
                                   "frames_per_step", "regions", "measure_on", "test"))
    start = check.number(table, "start_mm", "sweep", required=True, lo=0.0)
    step = check.number(table, "step_um", "sweep", required=True, lo=0.0, lo_open=True)
    count = check.integer(table, "count", "sweep", required=True, lo=2, hi=100000)
    settle = check.number(table, "settle_s", "sweep", 0.2, lo=0.0, hi=600.0)
    frames = check.integer(table, "frames_per_step", "sweep", 1, lo=1, hi=1000)
    if step is not None and step < 0.2:
        check.problem("sweep.step_um", f"{step:g} um is below the stage's 0.2 um minimum "
                                       f"increment")
    regions = check.table(table, "regions", "sweep")
    check.unknown(regions, "sweep.regions", ("box_px", "rows", "cols", "margin", "robust",
                                             "trim_sigma"))
    box = None
    if "box_px" in regions and regions["box_px"] != "auto":
        box = check.box(regions["box_px"], "sweep.regions.box_px")
    grid = GridSpec(
        box_px=box,
        rows=check.integer(regions, "rows", "sweep.regions", 4, lo=1, hi=64),
        cols=check.integer(regions, "cols", "sweep.regions", 4, lo=1, hi=64),
        margin=check.number(regions, "margin", "sweep.regions", 0.1, lo=0.0, hi=0.45),
        robust=check.boolean(regions, "robust", "sweep.regions", True),
        trim_sigma=check.number(regions, "trim_sigma", "sweep.regions", 0.0, lo=0.0, hi=100.0),
    )
    if grid.rows * grid.cols < 2:
        check.problem("sweep.regions", "needs at least 2 regions (rows x cols) for a t-test")
    if None in (start, step, count):
        return None
    return SweepSpec(start_mm=start, step_um=step, count=count, settle_s=settle,
                     frames_per_step=frames, regions=grid,
                     measure_on=_measure_on(check, table, "sweep"),
                     test=check.string(table, "test", "sweep", "welch",
                                       choices=("welch", "paired")) or "welch")


def _cards(check: _Checker, data: dict) -> CardSpec | None:
    table = check.table(data, "cards", "", required=True)
    check.unknown(table, "cards", ("nominal_mm", "tolerance_pct", "frames", "regions", "robust",
                                   "min_area_px", "measure_on", "trim_sigma", "segment",
                                   "segment_factor",
                                   "segment_tolerance_mm", "match_window_mm",
                                   "edge_margin_px"))
    nominal = table.get("nominal_mm")
    pairs: list[tuple[str, float]] = []
    if not isinstance(nominal, dict) or not nominal:
        check.problem("cards.nominal_mm", f"expected a table of label = depth in mm, got "
                                          f"{_show(nominal)}")
    else:
        for label in nominal:
            value = check.number(nominal, label, "cards.nominal_mm", lo=0.0, lo_open=True)
            if value is not None:
                pairs.append((str(label), value))
    tolerance = check.number(table, "tolerance_pct", "cards", 1.0, lo=0.0, lo_open=True, hi=100)
    frames = check.integer(table, "frames", "cards", 1, lo=1, hi=1000)
    regions = check.regions(table, "regions", "cards")
    labels = {label for label, _ in pairs}
    for region in regions:
        if region.name not in labels:
            check.problem(f"cards.regions.{region.name}", "names no card in cards.nominal_mm")
    return CardSpec(nominal_mm=tuple(pairs), tolerance_pct=tolerance, frames=frames,
                    regions=regions, robust=check.boolean(table, "robust", "cards", True),
                    min_area_px=check.integer(table, "min_area_px", "cards", 2000, lo=1),
                    measure_on=_measure_on(check, table, "cards"),
                    trim_sigma=check.number(table, "trim_sigma", "cards", 3.0, lo=0.0, hi=100.0),
                    segment=check.string(table, "segment", "cards", "layers",
                                         choices=("layers", "planes")) or "layers",
                    segment_factor=check.integer(table, "segment_factor", "cards", 4, lo=1,
                                                 hi=32),
                    segment_tolerance_mm=check.number(table, "segment_tolerance_mm", "cards",
                                                      2.0, lo=0.0, lo_open=True),
                    match_window_mm=check.number(table, "match_window_mm", "cards", 4.0,
                                                 lo=0.0, lo_open=True),
                    edge_margin_px=check.number(table, "edge_margin_px", "cards", 0.0,
                                                lo=0.0, hi=1000.0))


def _shot(check: _Checker, data: dict) -> ShotSpec:
    table = check.table(data, "shot", "")
    check.unknown(table, "shot", ("frames", "regions", "robust", "measure_on", "trim_sigma"))
    return ShotSpec(frames=check.integer(table, "frames", "shot", 1, lo=1, hi=1000),
                    regions=check.regions(table, "regions", "shot"),
                    robust=check.boolean(table, "robust", "shot", True),
                    measure_on=_measure_on(check, table, "shot"),
                    trim_sigma=check.number(table, "trim_sigma", "shot", 3.0, lo=0.0, hi=100.0))


def _measure_on(check: _Checker, table: dict, where: str) -> str:
    """Which depth map the planes are fitted on: the fused OCFN depth or stereo alone."""
    return check.string(table, "measure_on", where, "fused", choices=MEASURE_ON) or "fused"


def _capture(check: _Checker, data: dict) -> CaptureSpec:
    table = check.table(data, "capture", "")
    check.unknown(table, "capture", ("poses", "board", "square_mm"))
    board = table.get("board", [9, 6])
    if (not isinstance(board, list) or len(board) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 2 for v in board)):
        check.problem("capture.board", f"expected [columns, rows] of inner corners (integers "
                                       f">= 2), got {_show(board)}")
        board = [9, 6]
    return CaptureSpec(poses=check.integer(table, "poses", "capture", 12, lo=1, hi=1000),
                       board=(board[0], board[1]),
                       square_mm=check.number(table, "square_mm", "capture", 5.0, lo=0.0,
                                              lo_open=True))


_PROTOCOLS = {"stage_sweep": _sweep, "card_depth": _cards, "single_shot": _shot,
              "calibration_capture": _capture}


def _acceptance(check: _Checker, data: dict, kind: str | None) -> tuple[Criterion, ...]:
    table = check.table(data, "acceptance", "")
    known = CRITERIA.get(kind or "", {})
    out = []
    for name, spec in table.items():
        if name == "decision_rule":  # how the criteria are judged, read by parse_recipe
            continue
        key = f"acceptance.{name}"
        if name not in known:
            check.problem(key, f"unknown criterion for kind {kind!r} (expected one of: "
                               f"{', '.join(known) or 'none'})")
            continue
        if not isinstance(spec, dict):
            check.problem(key, f"expected {{ max = ..., unit = ... }}, {{ min = ... }} or "
                               f"{{ within = [lo, hi] }}, got {_show(spec)}")
            continue
        check.unknown(spec, key, ("max", "min", "within", "unit", "description"))
        unit, description = known[name]
        given = spec.get("unit", unit)
        if UNIT_ALIASES.get(given, given) != unit:
            check.problem(f"{key}.unit", f"{given!r} does not match the criterion's unit "
                                         f"{unit!r}")
        limits = [k for k in ("max", "min", "within") if k in spec]
        if len(limits) != 1:
            check.problem(key, f"needs exactly one of max, min, within (got "
                               f"{', '.join(limits) or 'none'})")
            continue
        which = limits[0]
        if which == "within":
            pair = spec["within"]
            if (not isinstance(pair, list) or len(pair) != 2
                    or not all(isinstance(v, int | float) and not isinstance(v, bool)
                               and math.isfinite(v) for v in pair) or pair[0] > pair[1]):
                check.problem(f"{key}.within", f"expected [low, high], finite, low <= high, got "
                                               f"{_show(pair)}")
                continue
            limit: float | tuple[float, float] = (float(pair[0]), float(pair[1]))
            comparison = "within"
        else:
            value = check.number(spec, which, key, required=True)
            if value is None:
                continue
            limit, comparison = value, "<=" if which == "max" else ">="
        out.append(Criterion(name=name, comparison=comparison, limit=limit, unit=unit,
                             description=str(spec.get("description", description))))
    return tuple(out)


__all__ = [
    "CRITERIA", "KINDS", "CaptureSpec", "CardSpec", "Criterion", "GridSpec", "NamedRegion",
    "Recipe", "RigSpec", "ShotSpec", "StageSpec", "SweepSpec", "load_recipe", "parse_recipe",
]
