"""Plans: a recipe turned into a generator of small frozen messages that never touch hardware.

The runner (:mod:`inspection.runner`) interprets the messages through a table of handlers; a
dry run (:func:`dry_run`) walks the same messages without hardware and reports every problem it
finds at once. Every message of a step carries the step index, so a resumed run simply skips
the steps its journal already holds.

A stage sweep step reads::

    Move(step=3, position_mm=5.09) -> Settle(step=3, seconds=0.2)
    -> Capture(step=3, frame=0, seed=...) -> Analyse(step=3) -> Checkpoint(step=3)
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from inspection.recipe import CaptureSpec, CardSpec, Recipe, ShotSpec, SweepSpec


@dataclass(frozen=True)
class Message:
    """Base class of every plan message; ``step`` is ``None`` for run-level messages."""

    step: int | None = None


@dataclass(frozen=True)
class Home(Message):
    """Home the stage (run level: not skipped on resume)."""


@dataclass(frozen=True)
class Move(Message):
    """Move the stage to an absolute position, mm, and verify it."""

    position_mm: float = 0.0


@dataclass(frozen=True)
class Settle(Message):
    """Wait for vibrations to die down after a move, s."""

    seconds: float = 0.0


@dataclass(frozen=True)
class Capture(Message):
    """Capture one raw frame; ``seed`` makes a virtual capture reproducible per step and frame."""

    frame: int = 0
    seed: int = 0
    pose: int | None = None


@dataclass(frozen=True)
class Analyse(Message):
    """Run the depth pipeline on the step's frames and fit the step's regions."""


@dataclass(frozen=True)
class Checkpoint(Message):
    """Write the step's journal entry (atomically); the step is then complete."""

    commanded_mm: float | None = None


@dataclass(frozen=True)
class Summarise(Message):
    """Build ``results.csv`` and ``analysis.json`` from the journal."""


def frame_seed(base: int, step: int, frame: int) -> int:
    """A capture seed derived from (base seed, step, frame): the same on every (re)run."""
    return int(np.random.SeedSequence([int(base), int(step), int(frame)]).generate_state(1)[0])


def plan_for(recipe: Recipe) -> Iterator[Message]:
    """The plan of a recipe, by kind (see the module docstring)."""
    protocol = recipe.protocol
    seed = recipe.camera_seed()
    if isinstance(protocol, SweepSpec):
        yield from sweep_plan(protocol, seed=seed,
                              home=recipe.rig.stage is not None and recipe.rig.stage.home)
    elif isinstance(protocol, CardSpec | ShotSpec):
        yield from shot_plan(protocol.frames, seed=seed)
    elif isinstance(protocol, CaptureSpec):
        yield from calibration_plan(protocol, seed=seed)
    else:  # pragma: no cover - recipes are validated
        raise TypeError(f"no plan for protocol {type(protocol).__name__}")


def sweep_plan(sweep: SweepSpec, *, seed: int = 0, home: bool = True) -> Iterator[Message]:
    """A stage sweep: at each position move, settle, capture the frames, analyse, checkpoint."""
    if home:
        yield Home()
    for step, position in enumerate(sweep.positions_mm()):
        yield Move(step=step, position_mm=position)
        if sweep.settle_s > 0:
            yield Settle(step=step, seconds=sweep.settle_s)
        for frame in range(sweep.frames_per_step):
            yield Capture(step=step, frame=frame, seed=frame_seed(seed, step, frame))
        yield Analyse(step=step)
        yield Checkpoint(step=step, commanded_mm=position)
    yield Summarise()


def shot_plan(frames: int, *, seed: int = 0) -> Iterator[Message]:
    """One step without motion (card depth, single shot): capture, analyse, checkpoint."""
    for frame in range(frames):
        yield Capture(step=0, frame=frame, seed=frame_seed(seed, 0, frame))
    yield Analyse(step=0)
    yield Checkpoint(step=0)
    yield Summarise()


def calibration_plan(capture: CaptureSpec, *, seed: int = 0) -> Iterator[Message]:
    """One step per board pose: capture and checkpoint; the calibration is solved at the end."""
    for pose in range(capture.poses):
        yield Capture(step=pose, frame=0, seed=frame_seed(seed, pose, 0), pose=pose)
        yield Checkpoint(step=pose)
    yield Summarise()


@dataclass
class DryRun:
    """What walking a plan found: counts, estimates and every problem."""

    steps: int = 0
    moves: int = 0
    captures: int = 0
    settle_s: float = 0.0
    travel_span_mm: tuple[float, float] | None = None
    disk_needed_bytes: int = 0
    disk_free_bytes: int | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def lines(self) -> list[str]:
        """A human-readable summary, one line each."""
        out = [f"steps: {self.steps}, moves: {self.moves}, captures: {self.captures}, "
               f"settling: {self.settle_s:.1f} s"]
        if self.travel_span_mm is not None:
            lo, hi = self.travel_span_mm
            out.append(f"stage positions: {lo:.4f} .. {hi:.4f} mm")
        free = "unknown" if self.disk_free_bytes is None else f"{self.disk_free_bytes / 1e9:.2f} GB"
        out.append(f"disk: needs about {self.disk_needed_bytes / 1e6:.1f} MB, free {free}")
        out.extend(f"problem: {p}" for p in self.problems)
        out.append("dry run: OK" if self.ok else f"dry run: {len(self.problems)} problem(s)")
        return out


def dry_run(plan: Iterator[Message], *, travel_mm: tuple[float, float] | None,
            frame_size: tuple[int, int] | None, calibration_size: tuple[int, int] | None,
            bytes_per_frame: int, bytes_per_step: int,
            disk_free_bytes: int | None) -> DryRun:
    """Walk a plan without hardware and check it.

    Parameters
    ----------
    plan : iterator of Message
    travel_mm : (min, max) or None
        The stage's travel, mm; every ``Move`` must lie inside it.
    frame_size, calibration_size : (width, height) or None
        The camera's raw frame size and the calibration's ``raw_size``, px; they must agree.
    bytes_per_frame, bytes_per_step : int
        Disk needed by one raw frame and by one step's depth maps (upper bounds).
    disk_free_bytes : int or None
        Free space where the run folder will be written.
    """
    report = DryRun(disk_free_bytes=disk_free_bytes)
    lo, hi = math.inf, -math.inf
    seen_moves = False
    for message in plan:
        if isinstance(message, Move):
            report.moves += 1
            seen_moves = True
            lo, hi = min(lo, message.position_mm), max(hi, message.position_mm)
            if travel_mm is not None and not (
                    travel_mm[0] <= message.position_mm <= travel_mm[1]):
                report.problems.append(
                    f"step {message.step}: move to {message.position_mm:.4f} mm is outside the "
                    f"stage travel {travel_mm[0]:g} .. {travel_mm[1]:g} mm")
        elif isinstance(message, Settle):
            report.settle_s += message.seconds
        elif isinstance(message, Capture):
            report.captures += 1
            report.disk_needed_bytes += bytes_per_frame
        elif isinstance(message, Checkpoint):
            report.steps += 1
            report.disk_needed_bytes += bytes_per_step
    if seen_moves:
        report.travel_span_mm = (lo, hi)
    if frame_size is not None and calibration_size is not None and \
            tuple(frame_size) != tuple(calibration_size):
        report.problems.append(
            f"the camera's frames are {frame_size[0]}x{frame_size[1]} px but the calibration "
            f"expects raw_size {calibration_size[0]}x{calibration_size[1]} px")
    if disk_free_bytes is not None and report.disk_needed_bytes > disk_free_bytes:
        report.problems.append(
            f"the run needs about {report.disk_needed_bytes / 1e6:.0f} MB but only "
            f"{disk_free_bytes / 1e6:.0f} MB are free")
    return report


__all__ = [
    "Analyse", "Capture", "Checkpoint", "DryRun", "Home", "Message", "Move", "Settle",
    "Summarise", "calibration_plan", "dry_run", "frame_seed", "plan_for", "shot_plan",
    "sweep_plan",
]
