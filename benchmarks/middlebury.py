"""Stereo accuracy on the Middlebury scenes: the product's outputs next to plain OpenCV SGBM.

Reads every scene in ``$OCFN_SHARED_DIR/data/stereo`` (default ``../shared/data/stereo`` from the
repository root; its README gives the encodings) and scores every valid ground-truth pixel of
four disparity maps:

``pfm``
    the product's ``disparity.pfm``: :func:`ocfn.pipeline.run_pipeline_rectified` (SGBM, the
    sub-pixel refinement, the verification, the cleaning) with its default options;
``tiff``
    the product's dense ``depth.tiff`` (the fused map, guided prior) converted back to
    disparity, ``d = f·B / Z - doffs``;
``sgbm``
    plain OpenCV ``StereoSGBM`` as the data README's baseline: blockSize 5, P1 600, P2 2400,
    uniquenessRatio 10, speckle 100/2, disp12MaxDiff 1, MODE_SGBM, on the colour images,
    ``numDisparities = ceil(ndisp / 16) * 16`` from 0;
``sgbm+fill``
    the same with every hole filled from its nearest valid left neighbour along the row (the
    right one at the start of a row): the trivial way to make SGBM dense.

Per map: **bad-2.0**, % of the valid GT pixels whose error exceeds 2 px *or that have no answer*
(a hole counts as bad); **density**, % of them with an answer; **MAE**, the mean ``|d - gt|`` in
px over the answered ones. The last column is the product's ``pfm`` scored the old way, holes
filled from the background (the smaller neighbouring disparity along the row), for comparison
with earlier tables.

The pipeline gets a calibration of the rectified pair: MiddEval3's ``calib.txt`` (f, baseline,
``doffs``) for the 2014 scenes; for the older scenes (no calibration) f = 1000 px, B = 100 mm,
doffs 0, which is exact for disparity (depth is only an intermediate here). Its working depth
range is the one the README's ``ndisp`` bound gives: disparities 1 .. ndisp px. Nothing is tuned
to the ground truth.

``--on-reject start`` keeps SGBM's value where the refinement does not refine a pixel
(:attr:`ocfn.refine.RefineParams.on_reject`), to compare with the default. ``--plane-fill``
fills each hole whose stereo rim is one plane with that plane (:mod:`ocfn.planefill`, off by
default).

Run: ``.venv/bin/python benchmarks/middlebury.py [--scenes NAME ...] [--on-reject MODE]
[--second-look] [--plane-fill] [--refine NAME=VALUE] [--verify NAME=VALUE]``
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

from ocfn.calibration import Calibration  # noqa: E402
from ocfn.io import read_pfm  # noqa: E402
from ocfn.pipeline import PipelineOptions, run_pipeline_rectified  # noqa: E402
from ocfn.refine import ON_REJECT, RefineParams  # noqa: E402
from ocfn.verify import VerifyParams  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_settings  # noqa: E402


def data_dir() -> Path:
    shared = os.environ.get("OCFN_SHARED_DIR")
    base = Path(shared) if shared else ROOT.parent / "shared"
    return base / "data" / "stereo"


def scene_dirs(names: list[str] | None = None) -> list[Path] | None:
    """The scene folders (``mb*``) of :func:`data_dir`, sorted; only ``names`` when given.

    None, with a message on stderr, when there is no data folder.
    """
    root = data_dir()
    if not root.is_dir():
        print(f"no Middlebury data at {root} (set OCFN_SHARED_DIR)", file=sys.stderr)
        return None
    dirs = sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("mb"))
    return [p for p in dirs if p.name in set(names)] if names else dirs


@dataclass
class Scene:
    name: str
    left: np.ndarray   # BGR uint8
    right: np.ndarray  # BGR uint8
    gt: np.ndarray     # float32 px, NaN unknown
    valid: np.ndarray  # bool: the pixels scored
    ndisp: int
    f_px: float = 1000.0
    baseline_mm: float = 100.0
    doffs_px: float = 0.0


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
        f_px = float(calib["cam0"].strip("[]").split()[0])
        cam = (f_px, float(calib["baseline"]), float(calib["doffs"]))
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
    extra = cam if name.startswith("mb2014Q-") else ()
    return Scene(name, cv2.imread(str(left), cv2.IMREAD_COLOR),
                 cv2.imread(str(right), cv2.IMREAD_COLOR), gt, valid, ndisp, *extra)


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


def fill_from_left(disp: np.ndarray) -> np.ndarray:
    """Fill NaN holes with the nearest valid value to their left along the row.

    Holes at the start of a row take the nearest valid value to their right; a row without any
    valid value stays NaN.
    """
    h, w = disp.shape
    ok = np.isfinite(disp)
    cols = np.arange(w)[None, :]
    left_idx = np.maximum.accumulate(np.where(ok, cols, -1), axis=1)
    right_idx = np.minimum.accumulate(np.where(ok, cols, w)[:, ::-1], axis=1)[:, ::-1]
    idx = np.where(left_idx >= 0, left_idx, right_idx)
    rows = np.arange(h)[:, None]
    out = disp[rows, np.clip(idx, 0, w - 1)]
    out[idx >= w] = np.nan
    return np.where(ok, disp, out).astype(np.float32)


def baseline_sgbm(scene: Scene, num: int) -> np.ndarray:
    m = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num, blockSize=5, P1=600, P2=2400,
                              uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                              disp12MaxDiff=1, mode=cv2.StereoSGBM_MODE_SGBM)
    raw = m.compute(scene.left, scene.right)
    d = raw.astype(np.float32) / 16
    d[raw < 0] = np.nan
    return d


def scene_calibration(scene: Scene) -> Calibration:
    """An ``ocfn-calibration/1`` object for the rectified pair (``doffs = cx_right - cx_left``)."""
    h, w = scene.gt.shape
    cx, cy = (w - 1) / 2, (h - 1) / 2

    def view(x0: int, cx_px: float) -> dict:
        K = [[scene.f_px, 0.0, cx_px], [0.0, scene.f_px, cy], [0.0, 0.0, 1.0]]
        return {"roi": [x0, 0, w, h], "K": K, "dist": [0.0] * 5}

    return Calibration.from_dict({
        "format": "ocfn-calibration/1", "raw_size": [2 * w, h], "pixel_pitch_mm": 0.005,
        "left": view(0, cx), "right": view(w, cx + scene.doffs_px),
        "R": np.eye(3).tolist(), "T": [-scene.baseline_mm, 0.0, 0.0], "metadata": {}})


def product(scene: Scene, options: PipelineOptions) -> tuple[np.ndarray, np.ndarray]:
    """The pipeline's ``disparity.pfm`` and its ``depth.tiff`` as disparity, px."""
    fb = scene.f_px * scene.baseline_mm
    near = fb / (scene.ndisp + scene.doffs_px)
    far = fb / (1.0 + scene.doffs_px)
    options = PipelineOptions(**{**options.__dict__, "depth_range_mm": (near, far)})
    result = run_pipeline_rectified(scene.left, scene.right, scene_calibration(scene), options)
    with np.errstate(divide="ignore", invalid="ignore"):
        dense = (fb / result.depth - scene.doffs_px).astype(np.float32)
    dense[~np.isfinite(dense)] = np.nan
    return result.disparity, dense


def score(disp: np.ndarray, scene: Scene) -> tuple[float, float, float]:
    """(bad-2.0 % with holes counted as bad, density %, MAE px over the answered pixels)."""
    d = disp[scene.valid]
    answered = np.isfinite(d)
    err = np.abs(d[answered] - scene.gt[scene.valid][answered])
    bad = (np.count_nonzero(err > 2.0) + np.count_nonzero(~answered)) / max(d.size, 1)
    mae = float(err.mean()) if err.size else float("nan")
    return 100 * float(bad), 100 * float(answered.mean()), mae


def score_filled(disp: np.ndarray, scene: Scene) -> float:
    """bad-2.0 % after filling holes from the background (the old table's protocol)."""
    err = np.abs(fill_from_background(disp)[scene.valid] - scene.gt[scene.valid])
    return 100 * float(np.mean(err > 2.0))


METHODS = ("pfm", "tiff", "sgbm", "sgbm+fill")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", help="scene folder names (default: all)")
    ap.add_argument("--no-refine", action="store_true", help="run the pipeline without refinement")
    ap.add_argument("--on-reject", choices=ON_REJECT, default=RefineParams().on_reject,
                    help="what a pixel the refinement does not refine gets (default: %(default)s)")
    ap.add_argument("--second-look", action="store_true",
                    help="refine the unrefined pixels again without the pre-blur "
                    "(ocfn.refine.second_look)")
    ap.add_argument("--plane-fill", action="store_true",
                    help="fill holes whose stereo rim is one plane with it (ocfn.planefill)")
    bench_settings.add_arguments(ap)
    args = ap.parse_args(argv)
    dirs = scene_dirs(args.scenes)
    if dirs is None:
        return 2
    refinement = bench_settings.build(RefineParams, args.refine, "refine",
                                      on_reject=args.on_reject, second_look=args.second_look)
    options = PipelineOptions(refine=not args.no_refine, plane_fill=args.plane_fill,
                              refinement=refinement,
                              verify=bench_settings.build(VerifyParams, args.verify, "verify"))
    cols = " | ".join(f"{m + ' bad2':>14s} {'dens':>5s} {'MAE':>5s}" for m in METHODS)
    print(f"{'scene':22s} | {cols} | {'pfm bg-fill':>11s} {'t[s]':>5s}")
    rows = []
    for d in dirs:
        scene = load_scene(d)
        num = 16 * math.ceil(scene.ndisp / 16)
        base = baseline_sgbm(scene, num)
        t0 = time.perf_counter()
        pfm, tiff = product(scene, options)
        elapsed = time.perf_counter() - t0
        maps = (pfm, tiff, base, fill_from_left(base))
        scores = [score(m, scene) for m in maps]
        old = score_filled(pfm, scene)
        rows.append((scene.name, scores, old))
        cells = " | ".join(f"{b:14.2f} {n:5.1f} {e:5.2f}" for b, n, e in scores)
        print(f"{scene.name:22s} | {cells} | {old:11.2f} {elapsed:5.2f}", flush=True)
    groups = {
        "MiddEval3 trainingQ": [r for r in rows if r[0].startswith("mb2014Q")],
        "2001-2006": [r for r in rows if not r[0].startswith("mb2014Q")],
        "all scenes": rows,
    }
    print()
    print(f"{'mean over':19s} {'n':>2s} | {cols} | {'pfm bg-fill':>11s}")
    for name, rs in groups.items():
        if not rs:
            continue
        means = np.mean([r[1] for r in rs], axis=0)
        old = np.mean([r[2] for r in rs])
        cells = " | ".join(f"{b:14.2f} {n:5.1f} {e:5.2f}" for b, n, e in means)
        print(f"{name:19s} {len(rs):2d} | {cells} | {old:11.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
