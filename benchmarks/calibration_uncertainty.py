"""Calibration uncertainties against the spread of repeated calibrations on the virtual rig.

A repeated calibration on a bench re-captures the board: each repetition here is its own capture
session, drawn from its seed: the sensor noise, and small moves of every board pose (a random
shift of up to ``--jitter`` mm, default 0.5, and a tilt of up to 2 × that many degrees, as a hand
or a robot re-placing the board would make). ``--jitter 0`` keeps the poses and changes only the
sensor noise: then the error the rendering fixes to each corner (texel sampling, printed grain)
comes back with every seed and the spread leaves it out. Each set is calibrated with
``inspection.calibrate``; for each parameter the standard deviation of the fitted values over the
repetitions is printed beside the mean of the standard uncertainty each fit states in
``metadata.uncertainty`` (frame-clustered covariance) and beside the Gauss-Newton one recorded
with it, with their ratios and the 95 % interval of the stated ratio from the spread's own
sampling (χ² with repetitions − 1 degrees of freedom), and beside the **repeatability**, the σ
of ``metadata.uncertainty.sensor_noise`` (the sensor noise alone, from a parametric bootstrap of
the corners: :mod:`inspection.calibrate.noise`), which is what ``--jitter 0`` repetitions should
scatter by. The issue's bar: within a factor 1.5. With ``--jitter 0`` each worker renders the
fixed poses once and draws only the sensor noise per repetition.

    python benchmarks/calibration_uncertainty.py [--seeds 24] [--poses 16] [--jitter 0.5]
                                                 [--scene charuco-board] [--fit-k3] [--workers 2]
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2
import numpy as np


def quantities(cal) -> dict[str, float]:
    """The parameters compared, by the metadata.uncertainty names."""
    from ocfn.rectify import Rectifier

    out = {"baseline_mm": cal.baseline_mm,
           "rectified_focal_px": Rectifier(cal).geometry.fx_px}
    for view in ("left", "right"):
        K = getattr(cal, view).K
        out |= {f"{view}.fx_px": K[0, 0], f"{view}.fy_px": K[1, 1], f"{view}.cx_px": K[0, 2],
                f"{view}.cy_px": K[1, 2], f"{view}.k1": getattr(cal, view).dist[0]}
    rvec = cv2.Rodrigues(np.asarray(cal.R, np.float64))[0].ravel()
    for i, axis in enumerate("xyz"):
        out[f"rvec_{axis}_mrad"] = 1e3 * rvec[i]
    for i, axis in enumerate("xyz"):
        out[f"T_{axis}_mm"] = cal.T[i]
    return out


def sigmas(u: dict) -> dict[str, float]:
    """The recorded standard uncertainties of :func:`quantities`."""
    out = {"baseline_mm": u["baseline_mm"], "rectified_focal_px": u["rectified_focal_px"]}
    for view in ("left", "right"):
        v = u[view]
        out |= {f"{view}.fx_px": v["fx_px"], f"{view}.fy_px": v["fy_px"],
                f"{view}.cx_px": v["cx_px"], f"{view}.cy_px": v["cy_px"],
                f"{view}.k1": v["dist"][0]}
    for i, axis in enumerate("xyz"):
        out[f"rvec_{axis}_mrad"] = 1e3 * u["rvec_rad"][i]
    for i, axis in enumerate("xyz"):
        out[f"T_{axis}_mm"] = u["T_mm"][i]
    return out


def jittered(scene, rng: np.random.Generator, jitter_mm: float):
    """``scene`` with every pose shifted by up to ``jitter_mm`` and tilted by up to 2× that (°)."""
    from dataclasses import replace

    poses = tuple(replace(p, center_mm=tuple(np.add(p.center_mm,
                                                    rng.uniform(-jitter_mm, jitter_mm, 3))),
                          rotation_deg=tuple(np.add(p.rotation_deg,
                                                    rng.uniform(-2 * jitter_mm, 2 * jitter_mm,
                                                                3))))
                  for p in scene.poses)
    return replace(scene, poses=poses)


#: the fixed poses' irradiance, rendered once per process (``--jitter 0``)
_RENDERED: dict[tuple[str, int], list[np.ndarray]] = {}


def one_repetition(scene: str, poses: int, seed: int, *, board, jitter_mm: float, fit_k3: bool
                   ) -> tuple[dict, dict, dict, dict]:
    """One repetition: its own capture session (noise seed; poses moved when ``jitter_mm``)."""
    from inspection.calibrate import Layout, calibrate_stereo
    from inspection.cameras import VirtualRig

    rig = VirtualRig(scene, seed=0)
    n = min(poses, len(rig.scene.poses))
    rng = np.random.default_rng(1000 + seed)
    if jitter_mm:
        shown = VirtualRig(jittered(rig.scene, rng, jitter_mm), seed=0)
        light = [shown.render(frame_index=i)[0] for i in range(n)]
    else:  # the same poses every time: only the sensor noise is drawn anew
        light = _RENDERED.get((scene, n)) or [rig.render(frame_index=i)[0] for i in range(n)]
        _RENDERED[(scene, n)] = light
    frames = [(f"pose{i:02d}", rig.sensor.expose(light[i], exposure_ms=rig.exposure_ms,
                                                  gain=rig.gain, rng=rng))
              for i in range(n)]
    fit = calibrate_stereo(frames, board=board, layout=Layout.from_calibration(rig.calibration),
                           fit_k3=fit_k3)
    u = fit.calibration.metadata["uncertainty"]
    return (quantities(fit.calibration), sigmas(u), sigmas(u["gauss_newton"]),
            sigmas(u["sensor_noise"]))


def ratio_interval(ratio: float, n: int, level: float = 0.95) -> tuple[float, float]:
    """Interval of σ / spread from the spread's own sampling: (n−1) s²/σ² ~ χ²(n−1)."""
    from scipy.stats import chi2

    a = (1 - level) / 2
    return (ratio * float(np.sqrt(chi2.ppf(a, n - 1) / (n - 1))),
            ratio * float(np.sqrt(chi2.ppf(1 - a, n - 1) / (n - 1))))


def main(argv: list[str] | None = None) -> int:
    from concurrent.futures import ProcessPoolExecutor
    from functools import partial

    from inspection.calibrate import make_board

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=24)
    parser.add_argument("--poses", type=int, default=16)
    parser.add_argument("--jitter", type=float, default=0.5, metavar="MM",
                        help="move each pose by up to this much per repetition (0: fixed poses)")
    parser.add_argument("--scene", default="calibration-board",
                        choices=("calibration-board", "charuco-board"))
    parser.add_argument("--fit-k3", action="store_true", help="fit k3 too")
    parser.add_argument("--workers", type=int, default=1, help="repetitions run in parallel")
    args = parser.parse_args(argv)
    board = (make_board("9x6", square_mm=4.0) if args.scene == "calibration-board" else
             make_board("charuco:11x8", square_mm=4.0, marker_mm=3.0, dictionary="DICT_5X5_100"))
    t0 = time.perf_counter()
    run = partial(one_repetition, args.scene, args.poses, board=board, jitter_mm=args.jitter,
                  fit_k3=args.fit_k3)
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            reps = list(pool.map(run, range(args.seeds)))
    else:
        reps = [run(seed) for seed in range(args.seeds)]
    values, recorded, gauss, noise = (list(x) for x in zip(*reps, strict=True))
    from inspection.cameras import VirtualRig

    truth = quantities(VirtualRig(args.scene).calibration)
    n = args.seeds
    print(f"{args.scene}, {args.poses} poses, {n} repetitions (noise seed; poses moved by up to "
          f"{args.jitter:g} mm / {2 * args.jitter:g}° each), k3 "
          f"{'fitted' if args.fit_k3 else 'fixed'}, {time.perf_counter() - t0:.0f} s\n")
    print("| quantity | rig (exact) | mean fitted | spread (std) | RMS error vs rig | σ stated "
          "(clustered) | σ / spread | 95 % interval | σ / RMS error | σ Gauss-Newton | GN / spread "
          "| σ sensor noise | noise / spread |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    inside = inside_gn = inside_noise = 0
    for key in values[0]:
        v = np.array([q[key] for q in values])
        s = np.array([q[key] for q in recorded])
        g = np.array([q[key] for q in gauss])
        z = np.array([q[key] for q in noise])
        spread = float(v.std(ddof=1))
        ratio = float(s.mean()) / spread if spread > 0 else float("inf")
        ratio_gn = float(g.mean()) / spread if spread > 0 else float("inf")
        ratio_noise = float(z.mean()) / spread if spread > 0 else float("inf")
        lo, hi = ratio_interval(ratio, n)
        rms_err = float(np.sqrt(np.mean((v - truth[key]) ** 2)))
        inside += 1 / 1.5 <= ratio <= 1.5
        inside_gn += 1 / 1.5 <= ratio_gn <= 1.5
        inside_noise += 1 / 1.5 <= ratio_noise <= 1.5
        print(f"| {key} | {truth[key]:.6g} | {v.mean():.6g} | {spread:.3g} | {rms_err:.3g} | "
              f"{s.mean():.3g} | {ratio:.2f} | {lo:.2f}–{hi:.2f} | {s.mean() / rms_err:.2f} | "
              f"{g.mean():.3g} | {ratio_gn:.2f} | {z.mean():.3g} | {ratio_noise:.2f} |")
    print(f"\nwithin a factor 1.5: clustered {inside} of {len(values[0])}, Gauss-Newton "
          f"{inside_gn} of {len(values[0])}, sensor noise (the repeatability) {inside_noise} of "
          f"{len(values[0])} (the spread over {n} repetitions is itself "
          f"uncertain by about {100 / np.sqrt(2 * (n - 1)):.0f} % (1 σ))")
    return 0


if __name__ == "__main__":
    sys.exit(main())
