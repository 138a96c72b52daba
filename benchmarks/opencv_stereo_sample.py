"""``ocfn calibrate`` against OpenCV's reference pipeline on OpenCV's public stereo sample.

The sample: the 13 pairs ``left01..left14.jpg`` / ``right01..right14.jpg`` (640×480, a 9×6
inner-corner chessboard) that OpenCV ships with its examples; Debian's ``opencv-doc`` package
installs them in ``/usr/share/doc/opencv-doc/examples/data``, and ``scripts/setup`` extracts
them from that package into ``.venv/share/opencv-stereo-sample`` (set ``OCFN_STEREO_SAMPLE`` to
use another folder). The square size is 1 (arbitrary units: the baseline comes out in squares).

Reference pipeline: ``findChessboardCorners``, ``cornerSubPix`` 11×11, ``calibrateCamera`` per
view, ``stereoCalibrate`` (intrinsics refined from the per-view start, as ``ocfn calibrate``).
The issue's bars: our RMS within 1.1× the reference's, baseline and focal lengths within 1 %.

    python benchmarks/opencv_stereo_sample.py [--data DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

CANDIDATES = ("/usr/share/doc/opencv-doc/examples/data",)


def locate(explicit: str | None = None) -> Path | None:
    """The folder holding left01.jpg .. right14.jpg, or ``None``."""
    root = Path(__file__).resolve().parent.parent
    for cand in (explicit, os.environ.get("OCFN_STEREO_SAMPLE"),
                 root / ".venv" / "share" / "opencv-stereo-sample", *CANDIDATES):
        if cand and all((Path(cand) / f).is_file() for f in ("left01.jpg", "right14.jpg")):
            return Path(cand)
    return None


def pairs(folder: Path) -> list[tuple[Path, Path]]:
    """The sample's (left, right) pairs, by number."""
    lefts = sorted(folder.glob("left[0-9][0-9].jpg"))
    return [(p, folder / p.name.replace("left", "right")) for p in lefts]


def reference(images: list[tuple[np.ndarray, np.ndarray]], inner=(9, 6)) -> dict:
    """OpenCV's reference pipeline (see the module docstring) on grey (left, right) images."""
    obj = np.zeros((inner[0] * inner[1], 3), np.float32)
    obj[:, :2] = np.mgrid[0:inner[0], 0:inner[1]].T.reshape(-1, 2)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    lp, rp = [], []
    for left, right in images:
        found = []
        for img in (left, right):
            ok, c = cv2.findChessboardCorners(img, inner, cv2.CALIB_CB_ADAPTIVE_THRESH
                                              | cv2.CALIB_CB_NORMALIZE_IMAGE)
            found.append(cv2.cornerSubPix(img, c, (11, 11), (-1, -1), crit) if ok else None)
        if found[0] is not None and found[1] is not None:
            lp.append(found[0])
            rp.append(found[1])
    size = images[0][0].shape[::-1]
    objs = [obj] * len(lp)
    _, K1, d1, _, _ = cv2.calibrateCamera(objs, lp, size, None, None)
    _, K2, d2, _, _ = cv2.calibrateCamera(objs, rp, size, None, None)
    rms, K1, d1, K2, d2, R, T, _, _ = cv2.stereoCalibrate(
        objs, lp, rp, K1, d1, K2, d2, size, flags=cv2.CALIB_USE_INTRINSIC_GUESS)
    return {"pairs": len(lp), "rms_px": rms, "baseline": float(np.linalg.norm(T)),
            "left_fx": K1[0, 0], "left_fy": K1[1, 1], "right_fx": K2[0, 0], "right_fy": K2[1, 1]}


def ours(images: list[tuple[np.ndarray, np.ndarray]], names: list[str],
         fit_k3: bool | None = None) -> tuple[dict, object]:
    """``inspection.calibrate`` on the same pairs (the views side by side, as --left/--right)."""
    from inspection.calibrate import FIT_K3, Layout, calibrate_stereo, make_board

    h, w = images[0][0].shape
    layout = Layout((2 * w, h), (0, 0, w, h), (w, 0, w, h), 0.0024)
    fit = calibrate_stereo(list(zip(names, images, strict=True)),
                           board=make_board("9x6", square_mm=1.0), layout=layout,
                           fit_k3=FIT_K3 if fit_k3 is None else fit_k3)
    cal = fit.calibration
    return {"pairs": len(fit.per_frame), "rms_px": fit.rms_px, "baseline": cal.baseline_mm,
            "left_fx": cal.left.K[0, 0], "left_fy": cal.left.K[1, 1],
            "right_fx": cal.right.K[0, 0], "right_fy": cal.right.K[1, 1]}, fit


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=None, help="folder with left01.jpg .. right14.jpg")
    parser.add_argument("--k3", choices=("default", "fit", "fix"), default="default",
                        help="fit k3 or hold it at 0 (default: inspection.calibrate's default)")
    args = parser.parse_args(argv)
    folder = locate(args.data)
    if folder is None:
        print("OpenCV's stereo sample not found: install Debian's opencv-doc package, run "
              "scripts/setup, or pass --data DIR", file=sys.stderr)
        return 2
    files = pairs(folder)
    images = [(cv2.imread(str(a), cv2.IMREAD_GRAYSCALE), cv2.imread(str(b), cv2.IMREAD_GRAYSCALE))
              for a, b in files]
    t0 = time.perf_counter()
    ref = reference(images)
    t_ref = time.perf_counter() - t0
    t0 = time.perf_counter()
    got, fit = ours(images, [a.name for a, _ in files],
                    None if args.k3 == "default" else args.k3 == "fit")
    t_ours = time.perf_counter() - t0
    u = fit.calibration.metadata["uncertainty"]
    print(f"{len(files)} pairs from {folder}; reference {t_ref:.1f} s, ocfn calibrate "
          f"{t_ours:.1f} s (with the uncertainty Jacobian)\n")
    print("| quantity | OpenCV reference | ocfn calibrate (± σ) | ours / reference |")
    print("|---|---:|---:|---:|")
    sig = {"baseline": u["baseline_mm"], "left_fx": u["left"]["fx_px"],
           "left_fy": u["left"]["fy_px"], "right_fx": u["right"]["fx_px"],
           "right_fy": u["right"]["fy_px"]}
    for key in ("pairs", "rms_px", "baseline", "left_fx", "left_fy", "right_fx", "right_fy"):
        s = f" ± {sig[key]:.3g}" if key in sig else ""
        print(f"| {key} | {ref[key]:.5g} | {got[key]:.5g}{s} | {got[key] / ref[key]:.4f} |")
    print(f"\nframes failed: {[f['name'] for f in fit.failed] or 'none'}; "
          f"{fit.calibration.metadata['fit']['method']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
