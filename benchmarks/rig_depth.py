"""Depth accuracy on the virtual rig: render each scene, run the pipeline, compare with truth.

For every scene one raw frame is rendered (seeded), ``ocfn.pipeline.run_pipeline`` computes the
fused and the stereo depth with the rig's calibration (or, with ``--calibration fitted``, with a
calibration fitted by ``inspection.calibrate`` from rendered board frames, the end-to-end chain),
and each labelled region is compared with the ground truth on the rectified left grid. Regions
are eroded by ``--erode`` px so that pixels straddling two surfaces do not count.

Columns: truth (median true depth, mm), fused median error (mm and %), fused RMSE (mm), stereo
coverage (share of the region with a stereo depth), stereo median error and RMSE (mm). For the
inclined sheet the tilt of a plane fitted to the fused depth is compared with the truth's.

    python benchmarks/rig_depth.py [--seed 1] [--mono guided] [--calibration rig|fitted]
                                   [--on-reject nan|keep] [--no-verify] [--save-images DIR]

``--on-reject keep --no-verify`` reproduces the pipeline before match verification and with the
refinement's rejected pixels keeping their SGBM values (the numbers before those fixes).

``--save-images`` writes ``DIR/<scene>_depth.png``: the rectified left view, the true depth
and the fused depth (same colour scale, NaN black), 4× smaller.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

#: scene -> (depth search range in mm, regions to report); the recipes give these ranges too
SCENES: dict[str, tuple[tuple[float, float], list[str]]] = {
    "resolution-target": ((195.0, 240.0), ["panel"]),
    "cards": ((200.0, 340.0), ["8", "9", "10", "J", "Q", "K"]),
    "inclined-sheet": ((190.0, 400.0), ["sheet", "board"]),
    "plaster-busts": ((220.0, 350.0), ["bust-left", "bust-right"]),
}


def fitted_calibration(seed: int):
    """Calibrate from the rig's 16 rendered board poses (what ``ocfn calibrate`` does)."""
    from inspection.calibrate import Layout, calibrate_stereo
    from inspection.cameras import VirtualRig

    rig = VirtualRig("calibration-board", seed=seed)
    frames = [(f"pose{i:02d}", rig.capture(pose=i).frame) for i in range(len(rig.scene.poses))]
    fit = calibrate_stereo(frames, board=(9, 6), square_mm=4.0,
                           layout=Layout.from_calibration(rig.calibration))
    print(f"fitted calibration: RMS {fit.rms_px:.3f} px, baseline {fit.calibration.baseline_mm:.4f}"
          f" mm, fx {fit.calibration.left.K[0, 0]:.1f} px", file=sys.stderr)
    return fit.calibration


def _stats(estimate: np.ndarray, truth: np.ndarray, mask: np.ndarray
           ) -> tuple[float, float, float, float]:
    """(coverage, median error, RMSE, share within 1 %) of ``estimate`` over ``mask``."""
    err = estimate[mask] - truth[mask]
    finite = np.isfinite(err)
    if not finite.any():
        return 0.0, float("nan"), float("nan"), 0.0
    within = float(np.mean(np.abs(err[finite]) <= 0.01 * truth[mask][finite]))
    return (float(finite.mean()), float(np.median(err[finite])),
            float(np.sqrt(np.mean(err[finite] ** 2))), within)


def save_depth_figure(path: Path, left: np.ndarray, truth: np.ndarray, fused: np.ndarray, *,
                      factor: int = 4) -> None:
    """Rectified left view | true depth | fused depth, side by side (8-bit colour PNG)."""
    lo, hi = np.nanpercentile(truth, (1, 99))
    size = (truth.shape[1] // factor, truth.shape[0] // factor)

    def colour(depth: np.ndarray) -> np.ndarray:
        scaled = np.clip((depth - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
        img = cv2.applyColorMap(np.rint(np.nan_to_num(scaled) * 255).astype(np.uint8),
                                cv2.COLORMAP_TURBO)
        img[~np.isfinite(depth)] = 0
        return cv2.resize(img, size, interpolation=cv2.INTER_AREA)

    grey = left.astype(np.float32)
    g_lo, g_hi = np.percentile(grey, (0.5, 99.5))
    grey = np.rint(np.clip((grey - g_lo) / max(g_hi - g_lo, 1.0), 0, 1) * 255).astype(np.uint8)
    grey = cv2.cvtColor(cv2.resize(grey, size, interpolation=cv2.INTER_AREA), cv2.COLOR_GRAY2BGR)
    gap = np.full((size[1], 8, 3), 255, np.uint8)
    cv2.imwrite(str(path), np.hstack([grey, gap, colour(truth), gap, colour(fused)]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--mono", default="guided")
    parser.add_argument("--fusion", default=None, help="fusion mode (default: the pipeline's)")
    parser.add_argument("--calibration", choices=("rig", "fitted"), default="rig")
    parser.add_argument("--on-reject", choices=("nan", "keep"), default=None,
                        help="what pixels the refinement rejects get (default: the pipeline's)")
    parser.add_argument("--no-verify", action="store_true", help="skip the match verification")
    parser.add_argument("--erode", type=int, default=3, help="px removed around each region")
    parser.add_argument("--scenes", nargs="*", default=list(SCENES))
    parser.add_argument("--save-images", type=Path, default=None, metavar="DIR")
    args = parser.parse_args(argv)

    from inspection.cameras import VirtualRig
    from ocfn.measure import fit_plane
    from ocfn.pipeline import PipelineOptions, run_pipeline
    from ocfn.refine import RefineParams

    calibration = fitted_calibration(args.seed) if args.calibration == "fitted" else None
    kernel = np.ones((2 * args.erode + 1, 2 * args.erode + 1), np.uint8)
    print(f"calibration: {args.calibration}; mono: {args.mono}; seed {args.seed}; regions eroded"
          f" by {args.erode} px; on_reject {args.on_reject or 'default'}; verify "
          f"{'off' if args.no_verify else 'on'}\n")
    print("| scene | region | truth mm | fused median err mm | err % | fused RMSE mm "
          "| fused within 1 % | stereo coverage % | stereo median err mm | stereo RMSE mm |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    notes = []
    for scene in args.scenes:
        depth_range, regions = SCENES[scene]
        rig = VirtualRig(scene, seed=args.seed)
        cap = rig.capture()
        options = {"mono": args.mono, "depth_range_mm": depth_range}
        if args.fusion:
            options["fusion"] = args.fusion
        if args.on_reject:
            options["refinement"] = RefineParams(on_reject=args.on_reject)
        if args.no_verify:
            options["verify"] = None
        t0 = time.perf_counter()
        result = run_pipeline(cap.frame, calibration or rig.calibration,
                              PipelineOptions(**options))
        elapsed = time.perf_counter() - t0
        truth = cap.truth
        if args.save_images:
            args.save_images.mkdir(parents=True, exist_ok=True)
            save_depth_figure(args.save_images / f"{scene}_depth.png", result.rectified_left,
                              truth.depth_mm, result.depth)
        for region in regions:
            mask = cv2.erode(truth.mask(region).astype(np.uint8), kernel).astype(bool)
            true_mm = float(np.median(truth.depth_mm[mask]))
            _, fused_med, fused_rmse, within = _stats(result.depth, truth.depth_mm, mask)
            cov, stereo_med, stereo_rmse, _ = _stats(result.stereo_depth, truth.depth_mm, mask)
            print(f"| {scene} | {region} | {true_mm:.2f} | {fused_med:+.3f} | "
                  f"{100 * fused_med / true_mm:+.2f} | {fused_rmse:.3f} | {100 * within:.1f} % | "
                  f"{100 * cov:.1f} | {stereo_med:+.3f} | {stereo_rmse:.3f} |")
            if scene == "inclined-sheet" and region == "sheet":
                true_fit = fit_plane(truth.depth_mm, mask, P1=result.P1)
                got_fit = fit_plane(result.depth, mask, P1=result.P1, robust=True)
                got, want = got_fit, true_fit
                notes.append(f"inclined sheet, plane fitted to the fused depth: tilt_x "
                             f"{got.tilt_x_deg:+.2f}° (truth {want.tilt_x_deg:+.2f}°), tilt_y "
                             f"{got.tilt_y_deg:+.2f}° (truth {want.tilt_y_deg:+.2f}°); "
                             f"robust-fit RMS {got.rms_um:.0f} µm")
        a, b = result.fit.get("a", float("nan")), result.fit.get("b", float("nan"))
        notes.append(f"{scene}: pipeline {elapsed:.2f} s, stereo valid fraction "
                     f"{result.valid_fraction:.3f}, scale fit a={a:.4f} b={b:.3f}")
    print()
    for note in notes:
        print(note)
    return 0


if __name__ == "__main__":
    sys.exit(main())
