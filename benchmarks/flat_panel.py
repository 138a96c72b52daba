"""Per-pixel precision of the stereo depth on a flat panel: noise, and what is not noise.

Renders the bundled resolution target (a flat chessboard panel with printed speckle at
212.5 mm, fronto-parallel) twice with the virtual rig, with two noise seeds and the same print,
runs the pipeline on each and compares the refined stereo depth with the rig's true depth on the
panel (eroded by 30 px). After a plane is removed from each error map (a calibration-level tilt
or offset is not per-pixel precision) the per-pixel error splits into

* the part **common to both seeds**, ``sqrt(mean(e1 · e2))``: what the print, the optics, the
  rectification and the estimator put in deterministically (the "copy of the print");
* the **seed-dependent** part, ``sqrt(var(e1 - e2) / 2)``: the sensor's noise propagated.

Also printed: the robust plane fit's RMS residual on the first frame (what a flatness
measurement sees), the share of pixels beyond 5 robust sigmas, and the split on the dark and
the light half of the pixels (by local brightness), by gradient quartile, and the tail beyond 5
sigma by distance to the nearest pixel without a refined depth. Targets (issue 9):
plane residual <= 50 µm RMS, < 0.1 % of the pixels beyond 5 sigma.

Run: ``.venv/bin/python benchmarks/flat_panel.py [--window 9] [--seeds 1 2] [--refine NAME=VALUE]
[--verify NAME=VALUE] [--vary KEY=VALUE]``
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_settings  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs=2, default=(1, 2))
    ap.add_argument("--window", type=int, default=None, help="refinement window (default: its own)")
    bench_settings.add_arguments(ap)
    ap.add_argument("--vary", action="append", default=[], metavar="KEY=VALUE",
                    help="a change to the scene (the rig's vary: dotted key, Python literal; "
                         "repeatable), e.g. panel.texture.texel_mm=0.0075")
    args = ap.parse_args(argv)
    from inspection.cameras import VirtualRig
    from ocfn.measure import fit_plane
    from ocfn.pipeline import PipelineOptions, run_pipeline
    from ocfn.refine import RefineParams
    from ocfn.verify import VerifyParams

    refinement = bench_settings.build(RefineParams, args.refine, "refine",
                                      **({} if args.window is None else {"window": args.window}))
    verify = bench_settings.build(VerifyParams, args.verify, "verify")
    options = PipelineOptions(depth_range_mm=(180.0, 250.0), refinement=refinement,
                              verify=verify)
    vary = {k: ast.literal_eval(v) for k, v in (item.split("=", 1) for item in args.vary)}
    errors, fits, last = [], [], None
    for seed in args.seeds:
        rig = VirtualRig("resolution-target", seed=seed, vary=vary or None)
        capture = rig.capture()
        truth = capture.truth
        (panel,) = [k for k, v in dict(truth.label_names).items() if v == "panel"]
        mask = cv2.erode((truth.labels == panel).astype(np.uint8),
                         np.ones((61, 61), np.uint8)).astype(bool)
        result = run_pipeline(capture.frame, rig.calibration, options)
        depth = result.measured_stereo_depth()
        errors.append(depth - truth.depth_mm)
        fits.append(fit_plane(depth, mask & np.isfinite(depth), P1=result.P1, robust=True))
        last = (mask, result)
    assert last is not None
    mask, result = last
    both = mask & np.isfinite(errors[0]) & np.isfinite(errors[1])
    ys, xs = np.nonzero(both)
    design = np.c_[np.ones(xs.size), xs, ys]

    def detrended(e: np.ndarray) -> np.ndarray:
        values = e[both]
        return values - design @ np.linalg.lstsq(design, values, rcond=None)[0]

    a, b = detrended(errors[0]), detrended(errors[1])
    sigma = 1.4826 * float(np.median(np.abs(a - np.median(a))))
    left = result.rectified_left.astype(np.float32)
    bright = cv2.blur(left, (9, 9))[both]
    grad = cv2.blur(np.hypot(cv2.Sobel(left, cv2.CV_32F, 1, 0), cv2.Sobel(left, cv2.CV_32F, 0, 1)),
                    (9, 9))[both]

    def split(sel: np.ndarray) -> str:
        common = np.sqrt(max(float(np.mean(a[sel] * b[sel])), 0.0)) * 1000
        noise = np.sqrt(float(np.var(a[sel] - b[sel])) / 2) * 1000
        return f"common {common:6.1f} µm, noise {noise:6.1f} µm"

    print(f"refinement window {refinement.window}; panel pixels with a refined depth in both "
          f"frames: {both.sum()} ({100 * both.sum() / max(mask.sum(), 1):.1f} % of the panel)")
    print(f"robust plane fit, RMS residual: {fits[0].rms_um:.1f} µm (seed {args.seeds[0]}), "
          f"{fits[1].rms_um:.1f} µm (seed {args.seeds[1]})")
    beyond = 100 * np.mean(np.abs(a) > 5 * sigma)
    print(f"per-pixel error after a plane: RMS {np.sqrt(np.mean(a * a)) * 1000:.1f} µm, robust "
          f"sigma {sigma * 1000:.1f} µm, beyond 5 sigma {beyond:.2f} %")
    print(f"  all pixels:        {split(np.ones(a.size, bool))}")
    median = np.median(bright)
    print(f"  darker half:       {split(bright < median)}")
    print(f"  lighter half:      {split(bright >= median)}")
    edges = np.quantile(grad, [0.25, 0.5, 0.75])
    for i, (lo, hi) in enumerate(zip([-np.inf, *edges], [*edges, np.inf], strict=True)):
        print(f"  gradient quartile {i + 1}: {split((grad > lo) & (grad <= hi))}")
    # where the tail lies: by distance to the nearest pixel without a refined depth (a hole)
    answered = np.isfinite(errors[0]) & np.isfinite(errors[1])
    dist = cv2.distanceTransform(answered.astype(np.uint8), cv2.DIST_L2, 3)[both]
    out = np.abs(a) > 5 * sigma
    print("beyond 5 sigma by distance to the nearest hole:")
    for lo, hi in ((0, 2), (2, 4), (4, 8), (8, 16), (16, np.inf)):
        sel = (dist >= lo) & (dist < hi)
        print(f"  {lo:>2}-{hi:<3} px: {100 * sel.mean():5.1f} % of the pixels, "
              f"{100 * out[sel].mean() if sel.any() else 0.0:6.2f} % of them beyond 5 sigma, "
              f"{100 * (out & sel).sum() / max(out.sum(), 1):5.1f} % of the tail")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
