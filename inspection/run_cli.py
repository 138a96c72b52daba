"""``ocfn run``: run recipes (or check them with ``--dry-run``, or ``--resume`` a run folder).

::

    ocfn run RECIPE.toml [RECIPE.toml ...] [--out runs/] [--verbose] [--no-report]
    ocfn run --dry-run RECIPE.toml
    ocfn run --resume runs/20261212T130501Z_resolution-30um
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import exitcodes
from inspection.verdict import verdict_lines


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``run`` sub-command."""
    parser = subparsers.add_parser(
        "run", help="run an inspection recipe and write a run folder",
        description="Run inspection recipes on a real or virtual rig; each run leaves a run "
                    "folder (frames, depth maps, results.csv, analysis.json, report.pdf).",
        epilog=exitcodes.help_epilog())
    parser.add_argument("recipes", nargs="*", type=Path, metavar="RECIPE",
                        help="recipe TOML files, run one after the other")
    parser.add_argument("--out", type=Path, default=Path("runs"),
                        help="folder for the run folders (default: runs/)")
    parser.add_argument("--dry-run", action="store_true",
                        help="walk the plan without hardware: travel, frame size, disk space")
    parser.add_argument("--resume", type=Path, metavar="RUN_DIR", action="append", default=[],
                        help="continue an interrupted run folder at its next step")
    parser.add_argument("--redo-missing", action="store_true",
                        help="with --resume: redo the completed steps whose files are missing or "
                        "changed (default: refuse, naming them)")
    parser.add_argument("--verbose", "-v", action="store_true", help="one line per step")
    parser.add_argument("--no-report", action="store_true", help="do not build report.pdf")
    parser.add_argument("--operator", help="operator name for the manifest and the report")
    parser.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from inspection.dry_run import dry_run_recipe
    from inspection.errors import RunError

    if not args.recipes and not args.resume:
        raise RunError("give at least one RECIPE or --resume RUN_DIR")
    if args.dry_run:
        if args.resume:
            raise RunError("--dry-run checks recipes; it cannot be combined with --resume")
        return max(dry_run_recipe(path, out=args.out) for path in args.recipes)
    worst = 0
    # SIGTERM stops a run like Ctrl-C from the first instant, before any run folder exists
    with terminate_as_interrupt():
        for run_dir in args.resume:
            worst = max(worst, resume_run(run_dir, verbose=args.verbose,
                                          report=not args.no_report, operator=args.operator,
                                          redo_missing=args.redo_missing))
        for path in args.recipes:
            worst = max(worst, run_recipe(path, out=args.out, verbose=args.verbose,
                                          report=not args.no_report, operator=args.operator))
    return worst


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that a run stops exactly as on Ctrl-C."""


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM into :class:`Terminated` (a ``KeyboardInterrupt``) inside the block."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):  # pragma: no cover - exercised through a subprocess
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupted(store) -> None:
    """Mark a run stopped before or between steps ``interrupted`` and print how to resume."""
    if store.status == "running":
        store.set_status("interrupted", f"interrupted after {len(store.completed_steps)} "
                                        f"completed step(s)")
    print(f"\nrun interrupted: {len(store.completed_steps)} step(s) kept in {store.root}; "
          f"continue with: ocfn run --resume {store.root}", file=sys.stderr)


def check_plan(recipe, travel_mm: tuple[float, float] | None) -> None:
    """Walk the recipe's plan against the stage's travel before anything moves.

    Raises :class:`~inspection.errors.RecipeError` naming the first target outside it.
    """
    from inspection.errors import RecipeError
    from inspection.plans import Move, plan_for

    if travel_mm is None:
        return
    lo, hi = travel_mm
    for message in plan_for(recipe):
        if isinstance(message, Move) and not lo - 1e-9 <= message.position_mm <= hi + 1e-9:
            problem = (f"{recipe.source}: step {message.step} moves to "
                       f"{message.position_mm!r} mm, outside the stage travel {lo:g} .. "
                       f"{hi:g} mm; nothing was moved (check the plan with --dry-run)")
            raise RecipeError(problem, [problem])


# --- the rig ---------------------------------------------------------------------------------
@contextmanager
def open_rig(recipe, *, calibration=None) -> Iterator[tuple[Any, Any, Any]]:
    """Open the recipe's stage and camera; yields ``(stage, camera, calibration)``."""
    from inspection.cameras import open_camera

    with ExitStack() as stack:
        stage = None
        if recipe.rig.stage is not None:
            from stage import open_stage

            stage = stack.enter_context(open_stage(recipe.rig.stage.url,
                                                   actuator=recipe.rig.stage.actuator))
        camera = open_camera(recipe.rig.camera, stage=stage, base_dir=recipe.source.parent)
        stack.callback(camera.close)
        if calibration is None:
            if recipe.rig.calibration == "from-camera":
                calibration = camera.calibration
            else:
                from ocfn.calibration import load_calibration, rms_warning

                calibration = load_calibration(recipe.rig.calibration)
                if (warning := rms_warning(calibration, source=str(recipe.rig.calibration))):
                    print(f"warning: {warning}", file=sys.stderr, flush=True)
        yield stage, camera, calibration


def _identity(obj: Any) -> dict[str, Any]:
    if is_dataclass(obj):
        return asdict(obj)
    if isinstance(obj, dict):
        return dict(obj)
    return {k: v for k, v in vars(obj).items() if not k.startswith("_")}


# --- running ---------------------------------------------------------------------------------
def run_recipe(path: Path, *, out: Path, verbose: bool = False, report: bool = True,
               operator: str | None = None) -> int:
    """Run one recipe into a new run folder; returns 0 on PASS, 1 on FAIL."""
    from inspection.dry_run import stage_travel
    from inspection.plans import Checkpoint, plan_for
    from inspection.recipe import load_recipe
    from inspection.store import RunStore

    recipe = load_recipe(path)
    planned = sum(isinstance(m, Checkpoint) for m in plan_for(recipe))
    check_plan(recipe, stage_travel(recipe))
    with open_rig(recipe) as (stage, camera, calibration):
        stage_id = None
        if stage is not None:
            check_plan(recipe, tuple(stage.travel_mm))
            stage_id = {"url": recipe.rig.stage.url, **_identity(stage.identify())}
        store = RunStore.create(out, name=recipe.name, kind=recipe.kind,
                                recipe_text=recipe.text, calibration=calibration.to_dict(),
                                stage=stage_id, camera=dict(camera.identity()),
                                operator=operator or recipe.operator, lock_run=True)
        try:
            store.manifest["planned_steps"] = planned
            store.manifest["recipe"]["source"] = str(Path(path).resolve())
            store.save()
            print(f"run folder: {store.root}", flush=True)
            _execute(recipe, store, stage, camera, calibration, verbose)
        except KeyboardInterrupt:
            _interrupted(store)
            raise
        finally:
            store.lock.release()
    return _finish(store, report=report, operator=operator or recipe.operator)


def resume_run(run_dir: Path, *, verbose: bool = False, report: bool = True,
               operator: str | None = None, redo_missing: bool = False) -> int:
    """Continue an interrupted run at its next step (same recipe, same calibration)."""
    from inspection.dry_run import stage_travel
    from inspection.errors import RunError
    from inspection.recipe import parse_recipe
    from inspection.store import RunLock, RunStore, sha256_file
    from ocfn.calibration import load_calibration

    if not Path(run_dir).is_dir():
        raise RunError(f"{run_dir} is not a run folder (no such folder)")
    if not (Path(run_dir) / "manifest.json").is_file():
        raise RunError(f"{run_dir} is not a run folder (no manifest.json)")
    lock = RunLock.acquire(run_dir)  # before anything else: one process per run folder
    store = None
    try:
        store = RunStore.open(run_dir)
        store.lock = lock
        if store.status == "completed":
            raise RunError(f"{run_dir}: the run is already completed; nothing to resume")
        calib_path = store.path(store.manifest["calibration"].get("file") or "calibration.json")
        expected = store.manifest["calibration"].get("sha256")
        if not calib_path.is_file():
            raise RunError(f"{calib_path}: missing; a resumed run needs the calibration it "
                           f"started with")
        if expected and sha256_file(calib_path) != expected:
            raise RunError(f"{calib_path}: changed since the run started (sha256 differs from "
                           f"manifest.json); a resumed run must use the exact calibration "
                           f"(restore it, or start a new run)")
        _check_journal(store, redo_missing)
        source = store.manifest["recipe"].get("source") or str(store.path("recipe.toml"))
        recipe = parse_recipe(store.path("recipe.toml").read_text(encoding="utf-8"),
                              source=source, check_paths=False)
        check_plan(recipe, stage_travel(recipe))
        calibration = load_calibration(calib_path)
        done = len(store.completed_steps)
        print(f"resuming {store.root} after {done} completed step(s)", flush=True)
        store.mark_resumed()
        with open_rig(recipe, calibration=calibration) as (stage, camera, calibration):
            _execute(recipe, store, stage, camera, calibration, verbose)
    except KeyboardInterrupt:
        if store is not None:
            _interrupted(store)
        raise
    finally:
        lock.release()
    return _finish(store, report=report, operator=operator or store.manifest.get("operator"))


def _check_journal(store, redo_missing: bool) -> None:
    """Every journalled file must be there with its hash, or (``--redo-missing``) be redone."""
    from inspection.errors import RunError

    problems = store.verify_steps()
    if not problems:
        return
    listed = "; ".join(f"step {step}: {name} {what}" for step, name, what in problems[:6])
    more = f" (and {len(problems) - 6} more)" if len(problems) > 6 else ""
    if not redo_missing:
        raise RunError(f"{store.root}: the journal names files that are not as written: "
                       f"{listed}{more}; restore them, or pass --redo-missing to redo those "
                       f"steps")
    steps = {step for step, _, _ in problems}
    print(f"redoing step(s) {', '.join(map(str, sorted(steps)))}: {listed}{more}",
          file=sys.stderr)
    store.forget_steps(steps)


def _execute(recipe, store, stage, camera, calibration, verbose: bool) -> None:
    from tqdm import tqdm

    from inspection.plans import plan_for
    from inspection.runner import RunContext, execute

    planned = store.manifest.get("planned_steps")
    with tqdm(total=planned, initial=len(store.completed_steps), unit="step",
              desc=recipe.name, file=sys.stderr, dynamic_ncols=True) as bar:
        context = RunContext(recipe=recipe, store=store, camera=camera,
                             calibration=calibration, options=recipe.options,
                             stage=stage, verbose=verbose, progress=bar, log=tqdm.write)
        try:
            execute(context, plan_for(recipe))
        except KeyboardInterrupt:
            bar.close()
            raise


def _finish(store, *, report: bool, operator: str | None) -> int:
    analysis = json.loads(store.path("analysis.json").read_text(encoding="utf-8"))
    for line in verdict_lines(analysis):
        print(line)
    status = exitcodes.OK if analysis["verdict"] == "PASS" else exitcodes.FAIL
    if report:
        status = max(status, _report(store.root, operator))
    print(f"run folder: {store.root}")
    return status


def _report(run_dir: Path, operator: str | None) -> int:
    from reports import build_report

    try:
        pdf = build_report(run_dir, operator=operator)
    except Exception as exc:  # noqa: BLE001 - the run is complete; the report is reported
        print(f"report: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return exitcodes.FAIL
    print(f"report: {pdf}")
    return exitcodes.OK
