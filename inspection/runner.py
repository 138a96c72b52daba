"""The runner: interprets a plan's messages through a table of handlers, on real or virtual
hardware, writing the run folder as it goes.

Hardware is reached only through the ``Stage`` and ``Camera`` protocols (contracts §2–3), the
depth only through :func:`ocfn.pipeline.run_pipeline`. A step is complete once its journal
entry is written; Ctrl-C (SIGINT), SIGTERM or a hardware error stops the stage, marks the run
``interrupted`` and leaves every completed step on disk for ``ocfn run --resume``.
"""

from __future__ import annotations

import logging
import signal
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

import exitcodes
import runformat
from inspection.analysis.regions import fit_regions, grid_regions, shot_regions, target_box
from inspection.analysis.truth import measured_stereo, truth_comparison
from inspection.errors import CameraError, RunError
from inspection.plans import (
    Analyse,
    Capture,
    Checkpoint,
    Home,
    Message,
    Move,
    Settle,
    Summarise,
)
from inspection.recipe import CaptureSpec, Recipe, SweepSpec
from inspection.store import RunLock, RunStore
from stage.connection import LinkStats

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from inspection.cameras.base import Camera
    from inspection.cameras.base import Capture as Frame
    from ocfn.calibration import Calibration
    from ocfn.pipeline import PipelineOptions
    from stage.api import Stage


@dataclass
class RunContext:
    """Everything the handlers share during one run."""

    recipe: Recipe
    store: RunStore
    camera: Camera
    calibration: Calibration | None
    options: PipelineOptions | None
    stage: Stage | None = None
    verbose: bool = False
    #: a tqdm progress bar (``update``, ``set_postfix_str``), or None
    progress: Any = None
    log: Callable[[str], None] = print
    #: ``(frame, calibration, options) -> DepthResult``; default ``ocfn.pipeline.run_pipeline``
    pipeline: Callable[..., Any] | None = None
    captures: list[Frame] = field(default_factory=list)
    frame_paths: list[str] = field(default_factory=list)
    position: dict[str, float | None] = field(default_factory=dict)
    entry: dict[str, Any] = field(default_factory=dict)
    step_started: float = 0.0
    #: seconds spent in each kind of message during the current step
    phases: dict[str, float] = field(default_factory=dict)
    current_step: int | None = None


class Runner:
    """Interprets plan messages; ``handlers`` maps each message class to its handler."""

    def __init__(self, context: RunContext) -> None:
        self.ctx = context
        self.handlers: dict[type[Message], Callable[[Any], None]] = {
            Home: self.home,
            Move: self.move,
            Settle: self.settle,
            Capture: self.capture,
            Analyse: self.analyse,
            Checkpoint: self.checkpoint,
            Summarise: self.summarise,
        }
        self._link_at_begin: LinkStats | None = None  # the stage link's counters at _begin

    def run(self, plan: Iterator[Message]) -> None:
        """Interpret every message, skipping the steps the journal already holds."""
        done = self.ctx.store.completed_steps
        for message in plan:
            if message.step is not None and message.step in done:
                continue
            handler = self.handlers.get(type(message))
            if handler is None:
                raise RunError(f"the runner has no handler for plan message "
                               f"{type(message).__name__} ({message!r})")
            start = time.perf_counter()
            handler(message)
            name = type(message).__name__.lower()
            self.ctx.phases[name] = self.ctx.phases.get(name, 0.0) + time.perf_counter() - start

    # --- handlers -------------------------------------------------------------------------------
    def home(self, message: Home) -> None:
        if self.ctx.stage is not None:
            self.ctx.stage.home()

    def move(self, message: Move) -> None:
        self._begin(message.step)
        if self.ctx.stage is None:
            raise RunError(f"step {message.step}: a Move needs a stage; the recipe has none")
        measured = self.ctx.stage.move_absolute(message.position_mm)
        self.ctx.position = {"commanded_mm": message.position_mm, "measured_mm": float(measured)}

    def settle(self, message: Settle) -> None:
        time.sleep(message.seconds)

    def capture(self, message: Capture) -> None:
        if self.ctx.current_step != message.step:  # a step without a move starts here
            self._begin(message.step)
        captured = seeded_capture(self.ctx.camera, message.seed, pose=message.pose)
        path = self.ctx.store.write_frame(_step(message), message.frame, captured.frame,
                                          bit_depth=_declared_bits(captured))
        self.ctx.captures.append(captured)
        self.ctx.frame_paths.append(path)

    def analyse(self, message: Analyse) -> None:
        ctx, step = self.ctx, _step(message)
        if not ctx.captures:
            raise RunError(f"step {step}: nothing captured before Analyse")
        pipeline = ctx.pipeline or _default_pipeline()
        start = time.perf_counter()
        results = [pipeline(c.frame, ctx.calibration, _options_for(ctx.options, c))
                   for c in ctx.captures]
        ctx.phases["pipeline"] = time.perf_counter() - start
        first = results[0]
        store = ctx.store
        entry = ctx.entry
        entry["depth"] = store.write_float(runformat.depth_file(step), first.depth)
        entry["stereo_depth"] = store.write_float(runformat.stereo_file(step),
                                                  measured_stereo(first))
        entry["summary"] = store.write_json(runformat.summary_file(step), first.summary())
        truth = getattr(ctx.captures[0], "truth", None)
        truth_depth = _truth_field(truth, "depth_mm")
        if truth_depth is not None:
            entry["truth"] = store.write_float(runformat.truth_file(step), truth_depth)
        source = measure_source(ctx.recipe)
        # measured on the refined stereo pixels (the others keep SGBM's pixel-locked value)
        maps = [measured_stereo(r) if source == "stereo" else r.depth for r in results]
        protocol = ctx.recipe.protocol
        if isinstance(protocol, SweepSpec):
            box = store.manifest.get("target", {}).get("box_px")
            if box is None:
                box, how = target_box(maps[0], protocol.regions, P1=first.P1)
                store.manifest["target"] = {"box_px": list(box), "source": how}
            regions = grid_regions(box, protocol.regions)
            robust, trim = protocol.regions.robust, protocol.regions.trim_sigma
        else:  # planes are found on the dense fused depth, whatever they are measured on
            assert not isinstance(protocol, CaptureSpec), "a calibration capture has no Analyse"
            regions = shot_regions(first.depth, protocol, P1=first.P1, truth=truth,
                                   blind_px=_blind_columns(first))
            robust, trim = protocol.robust, protocol.trim_sigma
        rows = fit_regions(maps, regions, P1=first.P1, robust=robust, trim_sigma=trim,
                           truth_depth=truth_depth, truth_labels=_truth_field(truth, "labels"),
                           truth_names=_truth_field(truth, "label_names"),
                           reference_maps=[measured_stereo(r) for r in results]
                           if source == "fused" else None)
        for row in rows:
            if row.get("mask_array") is not None:
                row["mask"] = store.write_mask(step, row["region"], row.pop("mask_array"))
            row.pop("mask_array", None)
        entry["regions"] = rows
        entry["measure_on"] = source
        if truth_depth is not None:
            entry["truth_comparison"] = truth_comparison(
                first, truth_depth, _truth_field(truth, "labels"),
                _truth_field(truth, "label_names") or {})
        entry["valid_fraction"] = float(first.valid_fraction)
        entry["timings_s"] = {k: float(v) for k, v in first.timings_s.items()}
        lossy = [c.metadata["lossy_compression"] for c in ctx.captures
                 if (getattr(c, "metadata", None) or {}).get("lossy_compression")]
        if first.warnings or lossy:
            entry["warnings"] = list(first.warnings) + sorted(set(lossy))
        not_metric = [i for i, r in enumerate(results) if not getattr(r, "depth_is_metric", True)]
        if not_metric:
            entry["depth_is_metric"] = False
            entry["not_metric_frames"] = not_metric

    def checkpoint(self, message: Checkpoint) -> None:
        ctx, step = self.ctx, message.step
        entry = {"index": step, "commanded_mm": message.commanded_mm,
                 "measured_mm": ctx.position.get("measured_mm"), "frames": ctx.frame_paths,
                 **ctx.entry}
        entry["capture"] = [dict(_metadata(c)) for c in ctx.captures]
        entry["elapsed_s"] = round(time.perf_counter() - ctx.step_started, 3)
        entry["phase_s"] = {k: round(v, 3) for k, v in ctx.phases.items()}
        link, before = _link_stats(ctx.stage), self._link_at_begin
        delta = link - before if link is not None and before is not None else None
        if delta is not None:  # the stage link's sends, resends and resyncs during this step
            entry["link"] = delta.as_dict()
        ctx.store.journal(entry)
        log.info("step %s done in %.1f s%s", step, entry["elapsed_s"],
                 f"; stage link: {delta}" if delta is not None else "")
        if ctx.progress is not None:
            ctx.progress.update(1)
        if ctx.verbose:
            ctx.log(step_line(entry, total=ctx.store.manifest.get("planned_steps")))
        ctx.captures, ctx.frame_paths, ctx.entry, ctx.position = [], [], {}, {}
        ctx.current_step = None

    def summarise(self, message: Summarise) -> None:
        from inspection.analysis.run import write_analysis

        spec, calibration = self.ctx.recipe.protocol, self.ctx.calibration
        if isinstance(spec, CaptureSpec):
            from inspection.analysis.calibration_fit import solve_calibration

            if calibration is None:
                raise RunError("a calibration capture needs the calibration the run started with")
            self.ctx.store.manifest["calibration_fit"] = solve_calibration(self.ctx.store, spec,
                                                                           calibration)
            self.ctx.store.save()
        write_analysis(self.ctx.store, self.ctx.recipe)

    def _begin(self, step: int | None) -> None:
        self.ctx.captures, self.ctx.frame_paths, self.ctx.entry = [], [], {}
        self.ctx.phases = {}
        self.ctx.current_step = step
        self.ctx.step_started = time.perf_counter()
        self._link_at_begin = _link_stats(self.ctx.stage)
        log.debug("step %s begins", step)
        if self.ctx.progress is not None and step is not None:
            self.ctx.progress.set_postfix_str(f"step {step}", refresh=False)


def _blind_columns(result: Any) -> int:
    """The result's blind band (``DepthResult.blind_columns``); 0 for a pipeline without one."""
    blind = getattr(result, "blind_columns", None)
    return int(blind()) if callable(blind) else 0


def measure_source(recipe: Recipe) -> str:
    """Which depth map the regions are fitted on: ``"fused"`` (default) or ``"stereo"``."""
    return getattr(recipe.protocol, "measure_on", "fused")


def seeded_capture(camera: Camera, seed: int, *, pose: int | None = None) -> Frame:
    """Capture with the plan's per-frame seed and pose (``Camera.capture``), so that a resumed
    run reproduces its frames; a real camera ignores both."""
    return camera.capture(seed=seed, pose=pose)


def step_line(entry: dict[str, Any], *, total: int | None = None) -> str:
    """One line per step for ``--verbose``."""
    depths = [r["depth_mm"] for r in entry.get("regions", []) if r.get("depth_mm") is not None]
    parts = [f"step {entry['index']}" + (f"/{total}" if total else "")]
    if entry.get("commanded_mm") is not None:
        parts.append(f"stage {entry['commanded_mm']:.4f} mm (measured "
                     f"{entry['measured_mm']:.5f})")
    if depths:
        parts.append(f"depth {np.mean(depths):.4f} mm, std {np.std(depths) * 1000:.1f} um over "
                     f"{len(depths)} regions")
    parts.append(f"{entry.get('elapsed_s', 0):.1f} s")
    return ": ".join(parts[:1]) + ": " + ", ".join(parts[1:])


def _link_stats(stage: Any) -> LinkStats | None:
    """The counters of the stage's link, or None for a stage that keeps none."""
    stats = getattr(stage, "link_stats", None)
    return stats if isinstance(stats, LinkStats) else None


def _default_pipeline() -> Callable[..., Any]:
    """:func:`ocfn.pipeline.run_pipeline`, imported when first needed."""
    from ocfn.pipeline import run_pipeline

    return run_pipeline


def _step(message: Message) -> int:
    """The step of a message that belongs to one (Move, Capture, Analyse, Checkpoint)."""
    if message.step is None:
        raise RunError(f"plan message {message!r} belongs to no step")
    return message.step


def _truth_field(truth: Any, name: str) -> Any:
    if truth is None:
        return None
    if isinstance(truth, dict):
        return truth.get(name)
    return getattr(truth, name, None)


def _declared_bits(capture: Any) -> int | None:
    """The bit depth a capture's metadata declares (``bit_depth``), or None."""
    value = (getattr(capture, "metadata", None) or {}).get("bit_depth")
    return int(value) if isinstance(value, int) and not isinstance(value, bool) else None


def _options_for(options: Any, capture: Any) -> Any:
    """The pipeline options for one capture: its declared bit depth where none is set."""
    bits = _declared_bits(capture)
    if bits is None or options is None or getattr(options, "bit_depth", 0) is not None:
        return options
    import dataclasses

    return dataclasses.replace(options, bit_depth=bits)


def _metadata(capture: Any) -> dict[str, Any]:
    meta = getattr(capture, "metadata", None) or {}
    return {k: v for k, v in meta.items() if isinstance(v, int | float | str | bool | type(None))}


class _Terminate(KeyboardInterrupt):
    """Raised in the main thread when SIGTERM arrives, so the run stops like on Ctrl-C."""


def _on_sigterm(signum, frame):  # pragma: no cover - exercised through a subprocess
    raise _Terminate()


def execute(context: RunContext, plan: Iterator[Message]) -> str:
    """Run a plan and keep the run folder consistent whatever happens; returns the status.

    On Ctrl-C / SIGTERM or a hardware error the stage is stopped and the run marked
    ``interrupted`` (the exception propagates); any other error marks it ``failed``.
    """
    from stage.errors import StageError

    store = context.store
    previous = signal.getsignal(signal.SIGTERM)
    if hasattr(signal, "SIGTERM") and _main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    if store.lock is None or not store.lock.held:  # a caller that did not lock the folder
        store.lock = RunLock.acquire(store.root)
    log.info("run %s: %s steps planned, %d already done", store.run_id,
             store.manifest.get("planned_steps"), len(store.completed_steps))
    try:
        Runner(context).run(plan)
    except KeyboardInterrupt as exc:
        _stop(context)
        why = "terminated (SIGTERM)" if isinstance(exc, _Terminate) else "interrupted (Ctrl-C)"
        store.set_status("interrupted", f"{why} after {len(store.completed_steps)} completed "
                                        f"step(s)")
        _partial_analysis(context)
        raise
    except (StageError, CameraError) as exc:
        _stop(context)
        store.set_status("interrupted", f"hardware error: {type(exc).__name__}: {exc}")
        _partial_analysis(context)
        code = getattr(exc, "exit_code", exitcodes.DEVICE)
        raise RunError(f"run {store.run_id} interrupted by a hardware error after "
                       f"{len(store.completed_steps)} completed step(s): {exc}; resume with "
                       f"`ocfn run --resume {store.root}`",
                       exit_code=exitcodes.DEVICE if code == exitcodes.BAD_INPUT else code,
                       ) from exc
    except OSError as exc:  # disk full, read-only: every completed step is kept; resumable
        _stop(context)
        why = f"I/O error: {exc.filename or ''}: {exc.strerror or exc}"
        try:
            store.set_status("interrupted", why)
        except OSError:
            pass  # the manifest cannot be written either; its journal is still whole
        raise RunError(f"run {store.run_id} stopped by an {why} after "
                       f"{len(store.completed_steps)} completed step(s); free space (or make "
                       f"the folder writable) and resume with `ocfn run --resume {store.root}`",
                       exit_code=exitcodes.IO_ERROR) from exc
    except BaseException as exc:
        _stop(context)
        store.set_status("failed", f"{type(exc).__name__}: {exc}")
        raise
    finally:
        store.lock.release()
        if _main_thread():
            signal.signal(signal.SIGTERM, previous)
    store.set_status("completed")
    log.info("run %s: completed", store.run_id)
    return store.status


def _partial_analysis(context: RunContext) -> None:
    """Write the analysis of the steps measured so far (verdict ``INCOMPLETE``), best effort,
    so that ``ocfn report`` can show an interrupted run."""
    from inspection.analysis.run import write_analysis

    try:
        write_analysis(context.store, context.recipe)
    except Exception as exc:  # noqa: BLE001 - the run is already stopping; say why, carry on
        print(f"warning: no analysis of the completed steps: {type(exc).__name__}: {exc}",
              file=sys.stderr)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _stop(context: RunContext) -> None:
    if context.stage is None:
        return
    try:
        context.stage.stop(immediate=True)
    except Exception as exc:  # noqa: BLE001 - stopping is best effort; report, never mask
        print(f"warning: could not stop the stage: {exc}", file=sys.stderr)


__all__ = ["RunContext", "Runner", "execute", "measure_source", "seeded_capture", "step_line"]
