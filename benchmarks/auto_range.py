"""The automatic depth range against the true one, on Middlebury and on the virtual rig.

Every scene runs through :func:`ocfn.pipeline.run_pipeline_rectified` (Middlebury) or
:func:`ocfn.pipeline.run_pipeline` (the rig) twice, with the same options but for the range:

* **auto**: no depth range at all; the coarse pass (:mod:`ocfn.autorange`) finds the band;
* **true**: the depth range of the ground truth itself (its smallest and largest disparity).

Middlebury MiddEval3 scenes use their own ``calib.txt`` (``--calib`` accepts it; its ``ndisp``
bounds the coarse pass). The 2001/2003/2005/2006 scenes have no ``calib.txt``: they get a
minimal rectified calibration (fx 1000 px, baseline 100 mm, ``doffs`` 0) and no disparity
limits, so the coarse pass searches 0 px up to half the view width. Ground-truth depths of the
rig are converted to disparities with the rig's rectified geometry.

Columns: the ground truth's 1st-99th percentile disparities, the band found, whether it holds
them, the full-resolution search (first disparity + count, auto / true), bad-2.0 of both runs
and their difference, scored two ways: **filled** (% of the scored GT pixels more than 2 px off
after filling holes from the background, the old way ``benchmarks/middlebury.py`` also prints)
and **holes** (a pixel without an answer counts as bad: the headline rule), and the coarse
pass's time. Targets: the band holds the percentiles on every scene; |bad-2.0 auto - true| <= 1
point.

``--floor`` adds a third run per scene: the true range widened on each side by the coarse
pass's own uncertainty (``COARSE_UNCERTAINTY_PX`` coarse px, ``1.5 * scale`` px at the scale
the auto run used), the band the coarse pass would give if its matches spanned exactly the
ground truth's range. Its bad-2.0 difference from the true run (both scorings) is the best the
method can do on the scene, with no false coarse match involved.

For every scene over 1 point the pixels that are bad in the auto run only are split by cause:
*out*, an auto match outside the true range (let in by the wider band); *fill out*, a hole
filled (from the background, as scored) with such a match; *in band*, the rest: matches or holes
that differ although every value lies inside the true range (the matcher's result depends on
the search window it is given, not only on the disparities it accepts).

``--widen LOW,HIGH`` widens the true run's range by LOW px below and HIGH px above: how much of a
scene's difference a search merely wider than the scene costs, with no coarse pass involved.

    python benchmarks/auto_range.py [--no-rig] [--no-middlebury] [--scenes NAME ...]
                                    [--widen LOW,HIGH] [--floor]
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from middlebury import fill_from_background, load_scene, scene_dirs  # noqa: E402

from ocfn.autorange import COARSE_UNCERTAINTY_PX  # noqa: E402
from ocfn.pipeline import PipelineOptions, run_pipeline, run_pipeline_rectified  # noqa: E402
from ocfn.rectified_calib import load_any_calibration, rectified_calibration  # noqa: E402
from ocfn.rectify import get_rectifier, rectified_geometry  # noqa: E402

RIG_SCENES = ("resolution-target", "cards", "inclined-sheet", "plaster-busts")


def bad2(disparity: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> float:
    """% of the valid GT pixels more than 2 px off, holes filled from the background."""
    filled = fill_from_background(disparity)
    return float(np.mean(np.abs(filled[valid] - gt[valid]) > 2.0) * 100)


def bad2_holes(disparity: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> float:
    """% of the valid GT pixels more than 2 px off or without an answer (a hole is bad)."""
    return float(np.mean(~(np.abs(disparity[valid] - gt[valid]) <= 2.0)) * 100)




#: px added below and above the ground truth's range in the "true" run (``--widen``)
WIDEN_PX = (0.0, 0.0)


def true_range_mm(geometry, gt_values: np.ndarray, widen_px: tuple[float, float] | None = None
                  ) -> tuple[float, float]:
    """The depth range (mm) of the ground truth's smallest and largest disparity (widened by
    ``widen_px``, default :data:`WIDEN_PX`; a far end at or beyond infinity becomes 1e9 mm)."""
    widen_px = WIDEN_PX if widen_px is None else widen_px
    d_min = float(gt_values.min()) - widen_px[0]
    d_max = float(gt_values.max()) + widen_px[1]
    f_b = geometry.fx_px * geometry.baseline_mm
    far = f_b / (d_min + geometry.doffs_px) if d_min + geometry.doffs_px > 0 else 1e9
    return f_b / (d_max + geometry.doffs_px), far


def row(name: str, gt: np.ndarray, valid: np.ndarray, auto, true, floor=None) -> dict:
    p1, p99 = (float(v) for v in np.percentile(gt[valid], [1, 99]))
    low, high = auto.depth_range["disparity_band_px"]
    out = {"scene": name, "p1": p1, "p99": p99, "low": low, "high": high,
           "holds": low <= p1 and high >= p99,
           "search_auto": auto.search, "search_true": true.search,
           "bad_auto": bad2(auto.disparity, gt, valid), "bad_true": bad2(true.disparity, gt, valid),
           "holes_auto": bad2_holes(auto.disparity, gt, valid),
           "holes_true": bad2_holes(true.disparity, gt, valid),
           "coarse_ms": 1e3 * auto.depth_range["coarse_time_s"],
           "metric": "/".join("y" if r.depth_is_metric else "n" for r in (auto, true))}
    out["diff"] = out["bad_auto"] - out["bad_true"]
    out["diff_holes"] = out["holes_auto"] - out["holes_true"]
    if floor is not None:
        out["floor"] = bad2(floor.disparity, gt, valid) - out["bad_true"]
        out["floor_holes"] = bad2_holes(floor.disparity, gt, valid) - out["holes_true"]
    out["causes"] = extra_error_causes(gt, valid, auto.disparity, true.disparity,
                                       true.depth_range["disparity_band_px"])
    return out


def extra_error_causes(gt: np.ndarray, valid: np.ndarray, auto: np.ndarray, true: np.ndarray,
                       true_band: tuple[float, float]) -> dict:
    """Points (% of the valid GT pixels) bad in the auto run only, by cause (module doc)."""
    filled_auto, filled_true = fill_from_background(auto), fill_from_background(true)
    worse = valid & (np.abs(filled_auto - gt) > 2.0) & ~(np.abs(filled_true - gt) > 2.0)
    low, high = true_band
    outside = (filled_auto < low - 0.5) | (filled_auto > high + 0.5)
    matched = np.isfinite(auto)
    n = max(1, int(valid.sum()))
    return {"worse": 100 * worse.sum() / n,
            "out": 100 * (worse & matched & outside).sum() / n,
            "fill_out": 100 * (worse & ~matched & outside).sum() / n,
            "in_band": 100 * (worse & ~outside).sum() / n}


def _runs(run, geometry, gt_values: np.ndarray, options: PipelineOptions, floor: bool):
    """The auto run, the true-range run and (``floor``) the true range widened by the coarse
    pass's uncertainty at the auto run's scale."""
    def ranged(widen_px=None):
        rng = true_range_mm(geometry, gt_values, widen_px)
        return run(PipelineOptions(**{**options.__dict__, "depth_range_mm": rng}))
    auto = run(options)
    widen = COARSE_UNCERTAINTY_PX * auto.depth_range["coarse_scale"]
    return auto, ranged(), ranged((widen, widen)) if floor else None


def middlebury_rows(names: set[str] | None, options: PipelineOptions, floor: bool = False):
    for folder in scene_dirs(sorted(names) if names else None) or []:
        scene = load_scene(folder)
        height, width = scene.gt.shape
        calib_txt = folder / "calib.txt"
        if calib_txt.is_file():
            cal = load_any_calibration(calib_txt)
        else:
            cal = rectified_calibration(fx_px=1000.0, cx_left_px=width / 2,
                                        cx_right_px=width / 2, cy_px=height / 2,
                                        baseline_mm=100.0, size_px=(width, height))
        runs = _runs(partial(run_pipeline_rectified, scene.left, scene.right, cal),
                     rectified_geometry(cal), scene.gt[scene.valid], options, floor)
        yield row(folder.name, scene.gt, scene.valid, *runs)


def rig_rows(names: set[str] | None, options: PipelineOptions, seed: int, floor: bool = False):
    from inspection.cameras import VirtualRig

    for name in RIG_SCENES:
        if names and name not in names:
            continue
        rig = VirtualRig(name, seed=seed)
        capture = rig.capture()
        cal = rig.calibration
        geometry = get_rectifier(cal).geometry
        truth = np.asarray(capture.truth.depth_mm, dtype=np.float64)
        valid = np.isfinite(truth)
        gt = np.full(truth.shape, np.nan, np.float32)
        gt[valid] = geometry.disparity_for_depth(truth[valid])
        runs = _runs(partial(run_pipeline, capture.frame, cal), geometry, gt[valid], options,
                     floor)
        yield row(f"rig {name}", gt, valid, *runs)


def _print_row(r: dict) -> None:
    (lo_a, num_a), (lo_t, num_t) = r["search_auto"], r["search_true"]
    line = (f"{r['scene']:22s} {r['p1']:6.1f}..{r['p99']:6.1f} {r['low']:6.1f}..{r['high']:6.1f}"
            f" {'yes' if r['holds'] else 'NO':>3s} {lo_a:>4d}+{num_a:<3d} {lo_t:>4d}+{num_t:<3d}"
            f" {r['bad_auto']:6.2f} {r['bad_true']:6.2f} {r['diff']:+6.2f}"
            f" {r['holes_auto']:6.2f} {r['holes_true']:6.2f} {r['diff_holes']:+6.2f}")
    if "floor" in r:
        line += f" {r['floor']:+6.2f} {r['floor_holes']:+6.2f}"
    print(line + f" {r['coarse_ms']:6.1f} {r['metric']:>4s}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", help="scene names (default: all)")
    ap.add_argument("--no-rig", action="store_true")
    ap.add_argument("--no-middlebury", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--widen", default="0,0", help="px below,above the true range (default 0,0)")
    ap.add_argument("--floor", action="store_true",
                    help="also run the true range widened by the coarse uncertainty")
    args = ap.parse_args(argv)
    global WIDEN_PX
    WIDEN_PX = tuple(float(v) for v in args.widen.split(","))
    names = set(args.scenes) if args.scenes else None
    options = PipelineOptions()
    floor_head = f" {'floor':>6s} {'floor':>6s}" if args.floor else ""
    print(f"{'':22s} {'GT p1..p99 px':>14s} {'band px':>14s} {'in':>3s} {'search auto':>8s} "
          f"{'true':>8s} {'filled: auto':>13s} {'true':>6s} {'diff':>6s} {'holes: auto':>12s}"
          f" {'true':>6s} {'diff':>6s}{floor_head} {'coarse':>6s} {'metric'}")
    rows = []
    sources = []
    if not args.no_middlebury:
        sources.append(middlebury_rows(names, options, args.floor))
    if not args.no_rig:
        sources.append(rig_rows(names, options, args.seed, args.floor))
    for source in sources:
        for r in source:
            rows.append(r)
            _print_row(r)
    if not rows:
        return 2
    over = [r for r in rows if abs(r["diff"]) > 1.0]
    if over:
        print("\nscenes over 1 point (filled): bad in the auto run only, points by cause")
        for r in over:
            c = r["causes"]
            print(f"{r['scene']:26s} worse {c['worse']:5.2f}: out {c['out']:5.2f}, fill out "
                  f"{c['fill_out']:5.2f}, in band {c['in_band']:5.2f}")
    held = sum(r["holds"] for r in rows)
    print(f"\nband holds the GT 1st-99th percentiles: {held}/{len(rows)} scenes")
    within = {}
    for key, what in (("diff", "filled"), ("diff_holes", "holes bad")):
        within[key] = sum(abs(r[key]) <= 1.0 for r in rows)
        worst = max(rows, key=lambda r: abs(r[key]))
        print(f"bad-2.0 ({what}) within 1 point of the true range: {within[key]}/{len(rows)}; "
              f"largest |diff| {abs(worst[key]):.2f} ({worst['scene']})")
        if args.floor:
            floor_key = "floor" if key == "diff" else "floor_holes"
            moved = [r["scene"] for r in rows if abs(r[floor_key]) > 1.0]
            print(f"  the true range widened by the coarse uncertainty moves it by more than 1 "
                  f"point on {len(moved)}/{len(rows)}: {', '.join(moved) or '-'}")
    print(f"mean bad-2.0 filled auto {np.mean([r['bad_auto'] for r in rows]):.2f} vs true "
          f"{np.mean([r['bad_true'] for r in rows]):.2f}; holes bad auto "
          f"{np.mean([r['holes_auto'] for r in rows]):.2f} vs true "
          f"{np.mean([r['holes_true'] for r in rows]):.2f}")
    return 0 if held == len(rows) and within["diff"] == len(rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
