"""The recipe's frozen specifications: each section's keys, types, defaults and bounds, once.

:mod:`inspection.recipe.fields` reads a TOML table against these classes: a field is an
allowed key, its annotation the type, its default the default, ``rule(...)`` its bounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from inspection.recipe.fields import rule
from runformat import KINDS  # the list of kinds is the run folder's (manifest and analysis)

if TYPE_CHECKING:
    from ocfn.pipeline import PipelineOptions

#: the protocol table each kind requires
PROTOCOL_TABLE = {
    "stage_sweep": "sweep",
    "card_depth": "cards",
    "single_shot": "shot",
    "calibration_capture": "capture",
}
MEASURE_ON = ("fused", "stereo")
#: which depth map the planes are fitted on: the fused OCFN depth or stereo alone
_MEASURE_ON = rule(choices=MEASURE_ON)
_TRIM = rule(lo=0.0, hi=100.0)
_FRAMES = rule(lo=1, hi=1000)
_POSITIVE = rule(lo=0.0, lo_open=True)


@dataclass(frozen=True)
class StageSpec:
    """The stage a recipe drives: a URL for :func:`stage.open_stage` and its options."""

    url: str
    actuator: str = "Z925"
    home: bool = True
    travel_mm: tuple[float, float] | None = None  # read by the rig: [min, max]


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

    box_px: tuple[int, int, int, int] | None = None  # read by the sweep: [x, y, w, h] or "auto"
    rows: int = field(default=4, metadata=rule(lo=1, hi=64))
    cols: int = field(default=4, metadata=rule(lo=1, hi=64))
    margin: float = field(default=0.1, metadata=rule(lo=0.0, hi=0.45))
    robust: bool = True
    trim_sigma: float = field(default=0.0, metadata=_TRIM)


@dataclass(frozen=True)
class SweepSpec:
    """A stage sweep: ``count`` positions from ``start_mm`` in ``step_um`` increments."""

    start_mm: float = field(metadata=rule(lo=0.0))
    step_um: float = field(metadata=_POSITIVE)
    count: int = field(metadata=rule(lo=2, hi=100000))
    settle_s: float = field(default=0.2, metadata=rule(lo=0.0, hi=600.0))
    frames_per_step: int = field(default=1, metadata=_FRAMES)
    regions: GridSpec = field(default_factory=GridSpec)  # the [sweep.regions] table
    measure_on: str = field(default="fused", metadata=_MEASURE_ON)
    test: str = field(default="welch", metadata=rule(choices=("welch", "paired")))

    def positions_mm(self) -> list[float]:
        """Commanded absolute positions, mm (rounded to the stage's 0.1 nm resolution)."""
        return [round(self.start_mm + i * self.step_um / 1000.0, 7) for i in range(self.count)]


@dataclass(frozen=True)
class CardSpec:
    """Card depth: nominal depths by label, a tolerance, optional fixed regions."""

    nominal_mm: tuple[tuple[str, float], ...]  # read by the section: label = depth
    tolerance_pct: float = field(default=1.0, metadata=rule(lo=0.0, lo_open=True, hi=100))
    frames: int = field(default=1, metadata=_FRAMES)
    regions: tuple[NamedRegion, ...] = ()  # read by the section: name = [x, y, w, h]
    robust: bool = True
    min_area_px: int = field(default=2000, metadata=rule(lo=1))
    measure_on: str = field(default="fused", metadata=_MEASURE_ON)
    trim_sigma: float = field(default=3.0, metadata=_TRIM)
    segment: str = field(default="layers", metadata=rule(choices=("layers", "planes")))
    segment_factor: int = field(default=4, metadata=rule(lo=1, hi=32))
    segment_tolerance_mm: float = field(default=2.0, metadata=_POSITIVE)
    match_window_mm: float = field(default=4.0, metadata=_POSITIVE)
    edge_margin_px: float = field(default=0.0, metadata=rule(lo=0.0, hi=1000.0))


@dataclass(frozen=True)
class ShotSpec:
    """A single shot: frames to capture and (optional) regions to fit planes to."""

    frames: int = field(default=1, metadata=_FRAMES)
    regions: tuple[NamedRegion, ...] = ()  # read by the section: name = [x, y, w, h]
    robust: bool = True
    measure_on: str = field(default="fused", metadata=_MEASURE_ON)
    trim_sigma: float = field(default=3.0, metadata=_TRIM)


@dataclass(frozen=True)
class CaptureSpec:
    """Calibration capture: board poses to capture and the board geometry."""

    poses: int = field(default=12, metadata=_FRAMES)
    board: tuple[int, int] = (9, 6)  # read by the section: [columns, rows] of inner corners
    square_mm: float = field(default=5.0, metadata=_POSITIVE)


@dataclass(frozen=True)
class Criterion:
    """One acceptance criterion: ``measured <= limit``, ``>= limit`` or ``within [lo, hi]``."""

    name: str
    comparison: str  # "<=" | ">=" | "within"
    limit: float | tuple[float, float]
    unit: str
    description: str


Protocol = SweepSpec | CardSpec | ShotSpec | CaptureSpec


@dataclass(frozen=True)
class Recipe:
    """A parsed, validated recipe."""

    name: str
    kind: str
    source: Path
    text: str
    rig: RigSpec
    protocol: Protocol
    #: the ``[ocfn]`` table, built and checked while parsing
    options: PipelineOptions
    acceptance: tuple[Criterion, ...] = ()
    description: str = ""
    #: how criteria are judged with their U: "guarded" (ISO 14253-1) or "simple" acceptance
    decision_rule: str = "guarded"
    operator: str | None = None

    def camera_seed(self) -> int:
        """The camera's base seed (0 when the camera table names none)."""
        seed = self.rig.camera.get("seed", 0)
        return int(seed) if isinstance(seed, int) else 0


__all__ = ["KINDS", "MEASURE_ON", "PROTOCOL_TABLE", "CaptureSpec", "CardSpec", "Criterion",
           "GridSpec", "NamedRegion", "Protocol", "Recipe", "RigSpec", "ShotSpec", "StageSpec",
           "SweepSpec"]
