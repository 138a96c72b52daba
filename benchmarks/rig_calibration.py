"""Calibration recovery: calibrate from the virtual rig's board frames, compare with the rig.

Renders the ``calibration-board`` scene's poses (seeded sensor noise), optionally writes them as
16-bit PNGs (the input of ``ocfn calibrate``), fits them with ``inspection.calibrate`` and prints
each recovered quantity beside the rig's exact value. The issue's bar: baseline and fx within
0.2 %, RMS reprojection error below 0.3 px.

    python benchmarks/rig_calibration.py [--seed 3] [--poses 16] [--frames-out DIR]
                                         [--scene charuco-board] [--k3 fit|fix]

``--scene charuco-board`` does the same with the 11 × 8-square ChArUco board (DICT_5X5_100,
4 mm squares, 3 mm markers) at the same poses.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np


def main(argv: list[str] | None = None) -> int:
    from inspection.calibrate import FIT_K3, Layout, calibrate_stereo, make_board
    from inspection.cameras import VirtualRig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--poses", type=int, default=None, help="first N poses (default all)")
    parser.add_argument("--frames-out", type=Path, default=None, metavar="DIR")
    parser.add_argument("--scene", default="calibration-board",
                        choices=("calibration-board", "charuco-board"))
    parser.add_argument("--k3", choices=("default", "fit", "fix"), default="default",
                        help="fit k3 or hold it at 0 (default: inspection.calibrate's default)")
    args = parser.parse_args(argv)

    rig = VirtualRig(args.scene, seed=args.seed)
    board = (make_board("9x6", square_mm=4.0) if args.scene == "calibration-board" else
             make_board("charuco:11x8", square_mm=4.0, marker_mm=3.0, dictionary="DICT_5X5_100"))
    n = len(rig.scene.poses) if args.poses is None else min(args.poses, len(rig.scene.poses))
    t0 = time.perf_counter()
    frames = [(f"pose{i:02d}.png", rig.capture(pose=i).frame) for i in range(n)]
    render_s = time.perf_counter() - t0
    if args.frames_out:
        args.frames_out.mkdir(parents=True, exist_ok=True)
        for name, frame in frames:
            cv2.imwrite(str(args.frames_out / name), frame)
    t0 = time.perf_counter()
    fit_k3 = FIT_K3 if args.k3 == "default" else args.k3 == "fit"
    fit = calibrate_stereo(frames, board=board, layout=Layout.from_calibration(rig.calibration),
                           fit_k3=fit_k3)
    fit_s = time.perf_counter() - t0
    cal, ref = fit.calibration, rig.calibration

    rows = [("baseline mm", ref.baseline_mm, cal.baseline_mm)]
    for view in ("left", "right"):
        K, Kr = getattr(cal, view).K, getattr(ref, view).K
        rows += [(f"{view} fx px", Kr[0, 0], K[0, 0]), (f"{view} fy px", Kr[1, 1], K[1, 1]),
                 (f"{view} cx px", Kr[0, 2], K[0, 2]), (f"{view} cy px", Kr[1, 2], K[1, 2]),
                 (f"{view} k1", getattr(ref, view).dist[0], getattr(cal, view).dist[0])]
    rot_true = np.degrees(np.linalg.norm(cv2.Rodrigues(ref.R)[0]))
    rot_err = np.degrees(np.linalg.norm(cv2.Rodrigues(cal.R @ ref.R.T)[0]))
    print(f"{args.scene}, {n} poses, seed {args.seed}: rendered in {render_s:.1f} s, "
          f"fitted in {fit_s:.1f} s (k3 {'fitted' if fit_k3 else 'fixed'}); "
          f"failed frames: {[f['name'] for f in fit.failed] or 'none'}\n")
    print("| quantity | rig (exact) | fitted | error | error % |")
    print("|---|---:|---:|---:|---:|")
    for name, want, got in rows:
        pct = 100 * (got - want) / want if want else float("nan")
        print(f"| {name} | {want:.5g} | {got:.5g} | {got - want:+.4g} | {pct:+.4f} |")
    print(f"| rotation between views deg | {rot_true:.4f} | | {rot_err:.4f} (angle of "
          f"R_fit·R_rigᵀ) | |")
    worst = max(max(f["left_rms_px"], f["right_rms_px"]) for f in fit.per_frame)
    print(f"\noverall RMS reprojection error {fit.rms_px:.4f} px; worst frame {worst:.4f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
