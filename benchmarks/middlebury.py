"""Stereo accuracy on the Middlebury scenes: the product's stereo next to plain OpenCV SGBM.

Reads every scene in ``$OCFN_SHARED_DIR/data/stereo`` (default ``../shared/data/stereo`` from the
repository root; its README gives the encodings), runs both matchers with the same disparity
search range (``numDisparities = ceil(ndisp / 16) * 16`` from 0), fills holes from the background
(the smaller neighbouring disparity along the row, as the data README's baseline does) and scores
every valid ground-truth pixel:

* **bad-2.0**: % of valid GT pixels with ``|d - gt| > 2`` px;
* **MAE**: mean ``|d - gt|`` in px.

The baseline is the data README's: ``StereoSGBM`` with blockSize 5, P1 600, P2 2400,
uniquenessRatio 10, speckle 100/2, disp12MaxDiff 1, MODE_SGBM, on the colour images. The
product is :func:`ocfn.stereo.compute_disparity` (MODE_SGBM_3WAY on grey, P1/P2 scaled to the
block, its left-right check) followed by :func:`ocfn.refine.refine_disparity`, with the same
hole filling for scoring.

Run: ``.venv/bin/python benchmarks/middlebury.py [--scenes NAME ...]``
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ocfn.io import read_pfm  # noqa: E402
from ocfn.refine import RefineParams, refine_disparity  # noqa: E402
from ocfn.stereo import DisparityRange, StereoParams, compute_disparity  # noqa: E402


def data_dir() -> Path:
    shared = os.environ.get("OCFN_SHARED_DIR")
    base = Path(shared) if shared else ROOT.parent / "shared"
    return base / "data" / "stereo"


@dataclass
class Scene:
    name: str
    left: np.ndarray   # BGR uint8
    right: np.ndarray  # BGR uint8
    gt: np.ndarray     # float32 px, NaN unknown
    valid: np.ndarray  # bool: the pixels scored
    ndisp: int


def _mask(path: Path) -> np.ndarray:
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) == 255


def load_scene(d: Path) -> Scene:
    """Read one scene folder with the encoding its group uses (see the data README)."""
    name = d.name
    if name.startswith("mb2014Q-"):
        left, right = d / "im0.png", d / "im1.png"
        gt = read_pfm(d / "disp0GT.pfm")
        valid = np.isfinite(gt)
        calib = dict(line.strip().split("=", 1) for line in
                     (d / "calib.txt").read_text().splitlines() if "=" in line)
        ndisp = int(calib["ndisp"])
    elif name.startswith("mb2001-"):
        left, right = d / "imL.png", d / "imR.png"
        gt_file, scale, ndisp = (("truedisp.pgm", 16.0, 16) if name.endswith("Tsukuba")
                                 else ("disp2.pgm", 8.0, 20))
        raw = cv2.imread(str(d / gt_file), cv2.IMREAD_GRAYSCALE)
        gt = raw.astype(np.float32) / scale
        valid = _mask(d / "all.png") & (raw > 0)
    elif name.startswith("mb2003Q-"):
        left, right = d / "imL.png", d / "imR.png"
        raw = cv2.imread(str(d / "disp2.png"), cv2.IMREAD_GRAYSCALE)
        gt = raw.astype(np.float32) / 4.0
        valid = _mask(d / "all.png") & (raw > 0)
        ndisp = 60
    elif name.startswith(("mb2005T-", "mb2006T-")):
        left, right = d / "view1.png", d / "view5.png"
        raw = cv2.imread(str(d / "disp1.png"), cv2.IMREAD_GRAYSCALE)
        gt = raw.astype(np.float32) / 3.0
        valid = raw > 0
        ndisp = 80
    else:
        raise ValueError(f"{d}: unknown scene group")
    gt = np.where(valid, gt, np.nan).astype(np.float32)
    return Scene(name, cv2.imread(str(left), cv2.IMREAD_COLOR),
                 cv2.imread(str(right), cv2.IMREAD_COLOR), gt, valid, ndisp)


def fill_from_background(disp: np.ndarray) -> np.ndarray:
    """Fill NaN holes along each row with the smaller of the nearest valid neighbours."""
    h, w = disp.shape
    ok = np.isfinite(disp)
    idx = np.where(ok, np.arange(w)[None, :], -1)
    left_idx = np.maximum.accumulate(idx, axis=1)
    idx_r = np.where(ok, np.arange(w)[None, :], w)
    right_idx = np.minimum.accumulate(idx_r[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    lv = np.where(left_idx >= 0, disp[rows, np.clip(left_idx, 0, w - 1)], np.inf)
    rv = np.where(right_idx < w, disp[rows, np.clip(right_idx, 0, w - 1)], np.inf)
    fill = np.minimum(lv, rv)
    out = np.where(ok, disp, fill)
    return np.where(np.isfinite(out), out, 0).astype(np.float32)


def baseline_sgbm(scene: Scene, num: int) -> np.ndarray:
    m = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num, blockSize=5, P1=600, P2=2400,
                              uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                              disp12MaxDiff=1, mode=cv2.StereoSGBM_MODE_SGBM)
    raw = m.compute(scene.left, scene.right)
    d = raw.astype(np.float32) / 16
    d[raw < 0] = np.nan
    return d


STEREO = StereoParams()
REFINE = RefineParams()


def product_stereo(scene: Scene, num: int, *, params: StereoParams = STEREO,
                   refine: bool = True, refine_params: RefineParams = REFINE) -> np.ndarray:
    d = compute_disparity(scene.left, scene.right, DisparityRange(0, num), params)
    if refine:
        grey_l = cv2.cvtColor(scene.left, cv2.COLOR_BGR2GRAY)
        grey_r = cv2.cvtColor(scene.right, cv2.COLOR_BGR2GRAY)
        d = refine_disparity(grey_l, grey_r, d, refine_params)
    return d


def score(disp: np.ndarray, scene: Scene) -> tuple[float, float, float]:
    """(bad-2.0 %, MAE px, % of scored pixels the matcher left unknown before filling)."""
    holes = float(np.mean(~np.isfinite(disp[scene.valid])) * 100)
    filled = fill_from_background(disp)
    err = np.abs(filled[scene.valid] - scene.gt[scene.valid])
    return float(np.mean(err > 2.0) * 100), float(np.mean(err)), holes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", help="scene folder names (default: all)")
    ap.add_argument("--no-refine", action="store_true", help="score the product without refinement")
    args = ap.parse_args(argv)
    root = data_dir()
    if not root.is_dir():
        print(f"no Middlebury data at {root} (set OCFN_SHARED_DIR)", file=sys.stderr)
        return 2
    dirs = sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("mb"))
    if args.scenes:
        dirs = [p for p in dirs if p.name in set(args.scenes)]
    print(f"{'scene':22s} {'ndisp':>5s} | {'SGBM bad2':>9s} {'MAE':>6s} {'holes':>6s} {'t[s]':>5s}"
          f" | {'ocfn bad2':>9s} {'MAE':>6s} {'holes':>6s} {'t[s]':>5s}")
    rows = []
    for d in dirs:
        scene = load_scene(d)
        num = 16 * math.ceil(scene.ndisp / 16)
        t0 = time.perf_counter()
        base = baseline_sgbm(scene, num)
        t1 = time.perf_counter()
        prod = product_stereo(scene, num, refine=not args.no_refine)
        t2 = time.perf_counter()
        b, p = score(base, scene), score(prod, scene)
        rows.append((scene.name, b, p))
        print(f"{scene.name:22s} {num:5d} | {b[0]:9.2f} {b[1]:6.3f} {b[2]:6.1f} {t1 - t0:5.2f}"
              f" | {p[0]:9.2f} {p[1]:6.3f} {p[2]:6.1f} {t2 - t1:5.2f}")
    groups = {
        "MiddEval3 trainingQ": [r for r in rows if r[0].startswith("mb2014Q")],
        "2001/2003 v2": [r for r in rows if r[0].startswith(("mb2001", "mb2003"))],
        "2005/2006 third": [r for r in rows if r[0].startswith(("mb2005", "mb2006"))],
        "all scenes": rows,
    }
    print()
    print(f"{'mean over':22s} {'n':>5s} | {'SGBM bad2':>9s} {'MAE':>6s} | {'ocfn bad2':>9s} "
          f"{'MAE':>6s}")
    for name, rs in groups.items():
        if not rs:
            continue
        b = np.mean([r[1][:2] for r in rs], axis=0)
        p = np.mean([r[2][:2] for r in rs], axis=0)
        print(f"{name:22s} {len(rs):5d} | {b[0]:9.2f} {b[1]:6.3f} | {p[0]:9.2f} {p[1]:6.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
