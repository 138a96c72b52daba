"""Time to build the acceptance report of a 34-step sweep (the paper's resolution test).

Makes a synthetic 34-step run folder with the report tests' generator (full-size 1200 x 1200 px
depth maps by default; four 2 x 2 grid regions of the first step get deviation maps), or takes a
real run folder with ``--run-dir``, and times ``build_report`` on it: with the Open3D 3D views
and without them (``OCFN_REPORT_3D=0``), and the pieces: reading and refitting (``build_assets``,
which also writes one PLY point cloud per step) and the offscreen renders. Best of ``--repeat``
runs, since the machine may be shared.

    python benchmarks/report_build.py [--steps 34] [--size 1200x1200] [--repeat 3]
    python benchmarks/report_build.py --run-dir runs/20261212T130501Z_resolution-30um
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run as a script: the packages and the tests' helpers

from reports import build_report, load_run  # noqa: E402
from reports.assets import build_assets  # noqa: E402
from reports.render3d import render_meshes  # noqa: E402
from tests.helpers import runfolder  # noqa: E402


def _fresh_copy(run: Path, scratch: Path) -> Path:
    return runfolder.copy_run(run, scratch / f"copy{time.perf_counter_ns()}")


def _timed(function) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=34)
    parser.add_argument("--size", default="1200x1200", help="WIDTHxHEIGHT of one view, px")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--run-dir", type=Path, help="a real run folder instead of a synthetic")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory(prefix="ocfn-report-bench-") as tmp:
        scratch = Path(tmp)
        if args.run_dir is not None:
            source = args.run_dir
            label = f"real run folder {source.name}"
        else:
            start = time.perf_counter()
            source = runfolder.make_sweep_run(scratch / "source", n_steps=args.steps,
                                              size=(width, height))
            label = (f"synthetic {args.steps}-step sweep, {width} x {height} px "
                     f"(generated in {time.perf_counter() - start:.1f} s)")
        run = load_run(source)
        print(f"# {label}: {len(run.steps)} steps, "
              f"{len(run.analysis.get('planes') or [])} deviation maps")
        rows: dict[str, list[float]] = {"build_report, 3D views on": [],
                                        "build_report, 3D views off": [],
                                        "  load + refit + clouds (build_assets)": [],
                                        "  offscreen renders": []}
        for _ in range(args.repeat):
            copy = _fresh_copy(source, scratch)
            rows["build_report, 3D views on"].append(_timed(lambda c=copy: build_report(c)))
            copy = _fresh_copy(source, scratch)
            os.environ["OCFN_REPORT_3D"] = "0"
            try:
                rows["build_report, 3D views off"].append(
                    _timed(lambda c=copy: build_report(c)))
            finally:
                del os.environ["OCFN_REPORT_3D"]
            copy = _fresh_copy(source, scratch)
            parts = scratch / f"parts{time.perf_counter_ns()}"
            parts.mkdir()
            loaded = load_run(copy)
            start = time.perf_counter()
            assets = build_assets(loaded, parts)
            rows["  load + refit + clouds (build_assets)"].append(time.perf_counter() - start)
            outcome = render_meshes(assets.jobs)
            rows["  offscreen renders"].append(outcome.seconds)
            if not outcome.ok:
                print(f"# renders failed: {outcome.reason}")
            shutil.rmtree(copy.parent)
        n_jobs = len(assets.jobs)
        print(f"| step ({args.repeat} runs) | best (s) | worst (s) |")
        print("| --- | --- | --- |")
        for name, values in rows.items():
            extra = f" ({n_jobs} images)" if "renders" in name else ""
            print(f"| {name}{extra} | {min(values):.2f} | {max(values):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
