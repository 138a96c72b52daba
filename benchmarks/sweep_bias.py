"""Resolution-sweep bias: plane fits on the rendered resolution target against stage travel.

The virtual rig renders the resolution target (a speckled chessboard panel at 212.5 mm carried by
the simulated stage) at a few stage positions; ``ocfn.pipeline.run_pipeline`` computes the depth
with the rig's calibration; ``ocfn.measure.fit_plane`` (robust) fits a plane to every tile of a
grid over the panel, on the stereo depth and on the fused depth, and to the same tiles of the
ground truth. Per position the table gives the commanded travel, the travel the truth shows
and the travel measured (mean over the tiles of the change of the plane's centre depth from the
first position), in µm; then the slope and offset of a line fitted to measured vs truth over
all positions, and the RMS of its residuals (the linearity). Targets: slope 1.00 ± 0.02,
linearity residual RMS ≤ 3 µm.

    .venv/bin/python benchmarks/sweep_bias.py [--positions 0,0.03,0.06,0.33,0.66,0.99]
        [--grid 4x4] [--on-reject nan|keep] [--no-verify] [--seed 1] [--texel-mm 0.015]

``--on-reject keep --no-verify`` measures the pipeline as it was before those fixes;
``--texel-mm`` renders the panel's printed texture on a finer (or coarser) texel grid than the
scene's 0.03 mm (the rig's ``vary`` of ``panel.texture.texel_mm``), to see how much of the
remaining error comes from the rig's texture sampling.
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2
import numpy as np


def _tiles(mask: np.ndarray, rows: int, cols: int, margin: float) -> list[tuple[int, ...]]:
    """A rows × cols grid over the panel's bounding box, shrunk by ``margin`` on each side."""
    ys, xs = np.nonzero(mask)
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    dx, dy = (x1 - x0) * margin, (y1 - y0) * margin
    box = (int(x0 + dx), int(y0 + dy), int(x1 - x0 - 2 * dx), int(y1 - y0 - 2 * dy))
    from ocfn.measure import region_grid

    return region_grid(box, rows, cols)


def _line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares ``y = slope·x + offset`` and the RMS of its residuals."""
    slope, offset = np.polyfit(x, y, 1)
    rms = float(np.sqrt(np.mean((y - (slope * x + offset)) ** 2)))
    return float(slope), float(offset), rms


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--positions", default="0,0.03,0.06,0.33,0.66,0.99",
                        help="stage positions, mm, comma-separated")
    parser.add_argument("--grid", default="4x4", help="tiles, ROWSxCOLS")
    parser.add_argument("--margin", type=float, default=0.1, help="box shrink per side (share)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--on-reject", choices=("nan", "keep"), default=None)
    parser.add_argument("--no-verify", action="store_true")
    parser.add_argument("--texel-mm", type=float, default=None,
                        help="texel of the panel's printed texture, mm (scene: 0.03)")
    args = parser.parse_args(argv)
    positions = [float(p) for p in args.positions.split(",")]
    rows, cols = (int(v) for v in args.grid.lower().split("x"))

    from tqdm import tqdm

    from inspection.cameras import VirtualRig
    from ocfn.measure import fit_plane
    from ocfn.pipeline import PipelineOptions, run_pipeline
    from ocfn.refine import RefineParams
    from stage import open_stage

    options: dict = {"depth_range_mm": (180.0, 250.0)}
    if args.on_reject:
        options["refinement"] = RefineParams(on_reject=args.on_reject)
    if args.no_verify:
        options["verify"] = None
    options = PipelineOptions(**options)

    vary = {"panel.texture.texel_mm": args.texel_mm} if args.texel_mm else None
    maps = {"truth": [], "stereo": [], "fused": []}
    tiles = None
    started = time.perf_counter()
    with open_stage("sim://?time_scale=1000") as stage, \
            VirtualRig("resolution-target", stage=stage, seed=args.seed, vary=vary) as rig:
        stage.home()
        for position in tqdm(positions, desc="positions", unit="pos", file=sys.stderr):
            stage.move_absolute(position)
            cap = rig.capture()
            result = run_pipeline(cap.frame, rig.calibration, options)
            if tiles is None:
                panel = cv2.erode(cap.truth.mask("panel").astype(np.uint8),
                                  np.ones((7, 7), np.uint8)).astype(bool)
                tiles = _tiles(panel, rows, cols, args.margin)
                P1 = result.P1
            for name, depth in (("truth", cap.truth.depth_mm), ("stereo", result.stereo_depth),
                                ("fused", result.depth)):
                maps[name].append([fit_plane(depth, tile, P1=P1, robust=True).center_depth_mm
                                   for tile in tiles])
    elapsed = time.perf_counter() - started
    depth = {name: np.asarray(v) for name, v in maps.items()}  # (positions, tiles), mm
    commanded = (np.asarray(positions) - positions[0]) * 1000.0
    travel = {name: ((v - v[0]) * 1000.0).mean(axis=1) for name, v in depth.items()}

    print(f"resolution target, {len(positions)} positions, {rows}x{cols} tiles, robust plane fits; "
          f"on_reject {options.refinement.on_reject}, verify "
          f"{'off' if options.verify is None else 'on'}; panel texel "
          f"{args.texel_mm or 'as the scene'} mm; {elapsed:.1f} s\n")
    print("| commanded um | truth um | stereo um | stereo - truth um | fused um | "
          "fused - truth um | stereo tile spread um |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for i in range(len(positions)):
        spread = float(np.std((depth["stereo"][i] - depth["stereo"][0]) * 1000.0))
        print(f"| {commanded[i]:.1f} | {travel['truth'][i]:.2f} | {travel['stereo'][i]:.2f} | "
              f"{travel['stereo'][i] - travel['truth'][i]:+.2f} | {travel['fused'][i]:.2f} | "
              f"{travel['fused'][i] - travel['truth'][i]:+.2f} | {spread:.2f} |")
    print()
    for name in ("stereo", "fused"):
        slope, offset, rms = _line(travel["truth"], travel[name])
        print(f"{name}: slope {slope:.4f} vs truth (target 1.00 ± 0.02), offset {offset:+.2f} µm, "
              f"linearity residual RMS {rms:.2f} µm (target ≤ 3)")
    slope, offset, rms = _line(commanded, travel["truth"])
    print(f"truth vs commanded: slope {slope:.5f}, offset {offset:+.3f} µm, RMS {rms:.3f} µm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
