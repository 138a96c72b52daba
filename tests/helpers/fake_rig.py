"""Fake hardware for the runner tests: an instant stage, a camera that encodes depth in its
frame, and a pipeline that decodes it, with a 5-step sweep recipe to run them."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from inspection.recipe import parse_recipe
from inspection.runner import RunContext
from inspection.store import RunStore
from tests.helpers.recipes import make_recipe

H, W, F = 48, 64, 60.0
P1 = np.array([[F, 0, W / 2, 0], [0, F, H / 2, 0], [0, 0, 1, 0]], dtype=np.float64)

RECIPE = make_recipe(name="fake-sweep", rig={"camera": {"seed": 5}},
                     sweep={"count": 5, "settle_s": 0.0, "frames_per_step": 2,
                            "regions": {"box_px": [8, 8, 48, 32], "rows": 2, "cols": 3}},
                     acceptance={"slope": {"within": [0.9, 1.1]}})


class FakeStage:
    """Moves instantly; can fail on a chosen move."""

    def __init__(self, fail_at_mm: float | None = None) -> None:
        self.pos, self.fail_at_mm, self.stopped = 0.0, fail_at_mm, 0

    def home(self) -> None:
        self.pos = 0.0

    def move_absolute(self, position_mm: float) -> float:
        from stage.errors import StageError

        if self.fail_at_mm is not None and abs(position_mm - self.fail_at_mm) < 1e-9:
            raise StageError("simulated servo fault")
        self.pos = position_mm
        return position_mm

    def position(self) -> float:
        return self.pos

    def stop(self, immediate: bool = True) -> None:
        self.stopped += 1


@dataclass
class FakeCapture:
    frame: np.ndarray
    metadata: dict = field(default_factory=dict)
    truth: object = None


class FakeCamera:
    """Encodes depth (µm above 200 mm) in a uint16 frame, with seeded noise."""

    def __init__(self, stage, interrupt_on: int | None = None) -> None:
        self.stage, self.count, self.interrupt_on = stage, 0, interrupt_on

    def capture(self, seed: int = 0, pose: int | None = None) -> FakeCapture:
        self.count += 1
        if self.interrupt_on is not None and self.count == self.interrupt_on:
            raise KeyboardInterrupt
        depth = 212.5 + (self.stage.position() - 5.0)
        rng = np.random.default_rng(seed)
        um = (depth - 200.0) * 1000.0 + rng.normal(0.0, 3.0, size=(H, W))
        truth = FakeTruth(np.full((H, W), depth, np.float32), np.ones((H, W), np.int16))
        return FakeCapture(np.round(um).astype(np.uint16), {"frame_count": self.count}, truth)


@dataclass
class FakeTruth:
    depth_mm: np.ndarray
    labels: np.ndarray


@dataclass
class FakeResult:
    depth: np.ndarray
    stereo_depth: np.ndarray
    P1: np.ndarray = field(default_factory=lambda: P1)
    valid_fraction: float = 1.0
    timings_s: dict = field(default_factory=lambda: {"total": 0.0})
    warnings: list = field(default_factory=list)

    def summary(self) -> dict:
        return {"P1": self.P1.tolist(), "timings_s": self.timings_s}


def fake_pipeline(frame, calibration, options) -> FakeResult:
    depth = (200.0 + frame.astype(np.float32) / 1000.0).astype(np.float32)
    return FakeResult(depth=depth, stereo_depth=depth.copy())


def fake_context(tmp_path: Path, stage, camera, store=None) -> RunContext:
    """A run context for ``RECIPE`` on ``stage`` and ``camera``; a new folder unless ``store``."""
    recipe = parse_recipe(RECIPE, source=tmp_path / "fake.toml")
    if store is None:
        store = RunStore.create(tmp_path / "runs", name=recipe.name, kind=recipe.kind,
                                recipe_text=recipe.text, calibration={}, stage={},
                                camera={"type": "fake"})
        store.manifest["planned_steps"] = recipe.protocol.count
    return RunContext(recipe=recipe, store=store, camera=camera, calibration=None,
                      options=None, stage=stage, pipeline=fake_pipeline, log=lambda s: None)

