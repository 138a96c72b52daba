"""End-to-end sweep benchmark: wall time of a whole recipe run, and what it measured.

Runs a recipe exactly as ``ocfn run`` does (virtual rig, simulated stage, run folder on disk,
no report), ``--repeat`` times, and prints the best wall time with the per-step breakdown and the
step-response table. Timings on a shared machine are noisy: report the best of a few.

    .venv/bin/python benchmarks/sweep.py                      # recipes/resolution-30um.toml
    .venv/bin/python benchmarks/sweep.py recipes/resolution-10um.toml --steps
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_once(recipe: Path, out: Path) -> tuple[float, Path]:
    from inspection.run_cli import run_recipe

    before = set(out.glob("*")) if out.exists() else set()
    start = time.perf_counter()
    run_recipe(recipe, out=out, report=False)
    wall = time.perf_counter() - start
    (run_dir,) = set(out.glob("*")) - before
    return wall, run_dir


def describe(run_dir: Path, wall: float, *, show_steps: bool) -> None:
    manifest = json.loads((run_dir / "manifest.json").read_text())
    analysis = json.loads((run_dir / "analysis.json").read_text())
    steps = manifest["steps"]
    elapsed = [s["elapsed_s"] for s in steps]
    pipeline = [s.get("timings_s", {}).get("total", float("nan")) for s in steps]
    print(f"\nrun folder: {run_dir.name}  ({len(steps)} steps)")
    print("| quantity | value |\n| --- | --- |")
    print(f"| wall time, whole run (s) | {wall:.1f} |")
    print(f"| per step, median (s) | {statistics.median(elapsed):.2f} |")
    print(f"| pipeline per frame, median (s) | {statistics.median(pipeline):.2f} |")
    print(f"| overhead outside the steps (s) | {wall - sum(elapsed):.1f} |")
    phases = sorted({k for s in steps for k in s.get("phase_s", {})})
    for phase in phases:
        values = [s.get("phase_s", {}).get(phase, 0.0) for s in steps]
        label = "analyse incl. pipeline" if phase == "analyse" else phase
        print(f"| per step in {label}, median (s) | {statistics.median(values):.2f} |")
    response = analysis.get("step_response")
    if response:
        fit = response["fit"]
        print(f"| slope (k=2) | {fit['slope']:.4f} ± {fit['slope_u']:.4f} |")
        print(f"| offset (µm) | {fit['offset_um']:.2f} |")
        print(f"| R² | {fit['r2']:.6f} |")
        print(f"| residual RMS (µm) | {fit['residual_rms_um']:.2f} |")
        print(f"| largest deviation (µm) | {fit['max_deviation_um']:.2f} |")
        print(f"| steps resolved | {response['resolved_count']}/{response['tested_count']} |")
        print(f"| smallest resolved step (µm) | {response['smallest_resolved_step_um']} |")
        rep = response["repeatability_um"]
        print(f"| repeatability (µm) | {'n/a' if rep is None else f'{rep:.2f}'} |")
        print(f"\ndecisive test: {response['test']}")
        print("\n| spacing (µm) | pairs | resolved, Welch | resolved, paired |\n"
              "| --- | --- | --- | --- |")
        for row in response["resolution_by_lag"]:
            print(f"| {row['step_um']:.0f} | {row['pairs']} | {row['welch_resolved']} "
                  f"({row['welch_resolved_fraction']:.2f}) | {row['paired_resolved']} "
                  f"({row['paired_resolved_fraction']:.2f}) |")
        if show_steps:
            print("\n| step | commanded µm | measured µm | std µm | U (k=2) µm | truth µm | "
                  "p Welch | p paired | resolved |\n"
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
            for s in response["steps"]:
                p = "" if s["p_welch"] is None else f"{s['p_welch']:.1e}"
                pp = "" if s["p_paired"] is None else f"{s['p_paired']:.1e}"
                std = "" if s["std_um"] is None else f"{s['std_um']:.2f}"
                truth = f"{s['truth_um']:.2f}" if "truth_um" in s else ""
                print(f"| {s['index']} | {s['commanded_um']:.1f} | {s['measured_um']:.2f} | "
                      f"{std} | {s['u_um']:.2f} | {truth} | {p} | {pp} | {s['resolved']} |")
    print(f"\nverdict: {analysis['verdict']}")
    for c in analysis["criteria"]:
        print(f"  {c['name']}: {c['measured']} {c['unit']} {c['comparison']} {c['limit']}: "
              f"{c['status']}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recipe", nargs="?", type=Path,
                        default=ROOT / "recipes" / "resolution-30um.toml")
    parser.add_argument("--repeat", type=int, default=1, help="runs; the best is reported")
    parser.add_argument("--out", type=Path, help="keep the run folders here")
    parser.add_argument("--steps", action="store_true", help="print the per-step table")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        results = [run_once(args.recipe, out) for _ in range(args.repeat)]
        walls = [w for w, _ in results]
        print(f"\n{args.recipe.name}: wall times (s): {', '.join(f'{w:.1f}' for w in walls)}; "
              f"best {min(walls):.1f}")
        wall, run_dir = min(results)
        describe(run_dir, wall, show_steps=args.steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
