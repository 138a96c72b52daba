"""Where the answers go on the Middlebury scenes: the disparity after each stage of the pipeline.

Runs :func:`ocfn.pipeline.run_pipeline_rectified` on every scene of ``benchmarks/middlebury.py``
(same data, calibration and working range) and records the disparity map after each stage:
SGBM (full width), the sub-pixel refinement, its second look without the pre-blur (with
``--second-look``), the match verification, the working-range check and the cleaning. The
stages are recorded by wrapping the functions ``ocfn.pipeline`` calls, for the length of one
run; nothing else changes. For each stage the table gives the mean over the scenes of bad-2.0
(a hole counted as bad), density and MAE on the answered pixels, as the Middlebury benchmark
scores them, and the share of the answers the stage removed that were right (error ≤ 2 px
against the ground truth): a stage that removes mostly right answers costs bad-2.0.

Run: ``.venv/bin/python benchmarks/middlebury_stages.py [--scenes NAME ...] [--on-reject MODE]
[--second-look]``
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import middlebury as mb  # noqa: E402

import ocfn.pipeline as pipeline  # noqa: E402
from ocfn.pipeline import PipelineOptions  # noqa: E402
from ocfn.refine import ON_REJECT, RefineParams  # noqa: E402

#: (stage name, the function of ocfn.pipeline whose first result is the map after it)
STAGES = (
    ("SGBM", "compute_disparity_full_width"),
    ("refinement", "refine_with_mask"),
    ("second look", "second_look"),
    ("verification", "distinct_matches"),
    ("working range", "within_working_range"),
    ("cleaning", "remove_small_regions"),
)


@contextmanager
def recorded(maps: dict[str, np.ndarray]) -> Iterator[None]:
    """Record the first map each stage function returns into ``maps`` while inside."""
    saved = {name: getattr(pipeline, name) for _, name in STAGES}

    def wrap(stage: str, func: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            out = func(*args, **kwargs)
            if stage not in maps:  # the cleaning runs twice when starts are kept
                first = out[0] if isinstance(out, tuple) else out
                maps[stage] = np.array(first, dtype=np.float32, copy=True)
            return out
        return call

    try:
        for stage, name in STAGES:
            setattr(pipeline, name, wrap(stage, saved[name]))
        yield
    finally:
        for name, func in saved.items():
            setattr(pipeline, name, func)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", help="scene folder names (default: all)")
    ap.add_argument("--on-reject", choices=ON_REJECT, default=RefineParams().on_reject)
    ap.add_argument("--second-look", action="store_true",
                    help="with the refinement's second look (ocfn.refine.second_look)")
    args = ap.parse_args(argv)
    dirs = mb.scene_dirs(args.scenes)
    if dirs is None:
        return 2
    options = PipelineOptions(refinement=RefineParams(on_reject=args.on_reject,
                                                      second_look=args.second_look))
    names = [stage for stage, _ in STAGES if args.second_look or stage != "second look"]
    scores: dict[str, list[tuple[float, float, float]]] = {n: [] for n in names}
    removed_right: dict[str, list[float]] = {n: [] for n in names[1:]}
    for d in dirs:
        scene = mb.load_scene(d)
        maps: dict[str, np.ndarray] = {}
        with recorded(maps):
            mb.product(scene, options)
        for name in names:
            scores[name].append(mb.score(maps[name], scene))
        for before, after in zip(names, names[1:], strict=False):
            gone = scene.valid & np.isfinite(maps[before]) & ~np.isfinite(maps[after])
            if gone.any():
                right = np.abs(maps[before][gone] - scene.gt[gone]) <= 2.0
                removed_right[after].append(float(right.mean()))
        print(f"{scene.name:22s} " + " | ".join(
            f"{b:5.1f} {n:5.1f} {e:4.2f}" for b, n, e in (scores[k][-1] for k in names)),
            flush=True)
    print(f"\nmeans over {len(dirs)} scenes, on_reject {args.on_reject!r}")
    print("| after | bad-2.0 % | density % | MAE px | right among the answers it removed |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for name in names:
        bad, dens, mae = np.mean(scores[name], axis=0)
        right = (f"{100 * np.mean(removed_right[name]):.0f} %"
                 if removed_right.get(name) else "-")
        print(f"| {name} | {bad:.1f} | {dens:.1f} | {mae:.2f} | {right} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
