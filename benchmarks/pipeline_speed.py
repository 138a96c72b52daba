"""Speed and memory of the OCFN pipeline on 1200×1200 views, and the fusion against griddata.

The scene is rendered here by ray casting (no project data needed): a textured background plane
at 320 mm tilted by 10°, six overlapping textured cards 10 mm apart at 220–270 mm, an inclined
sheet, and a textureless patch, seen by the reference rig (f = 4401 px, B = 4 mm, 1200×1200 px
per view) on one 12-bit raw frame with shot-like noise. The calibration is an ordinary
``ocfn-calibration/1`` object, so the pipeline runs exactly as on a camera frame.

Printed: the pipeline's own time per stage (best of ``--repeat`` runs, the machine is shared),
with and without the sub-pixel refinement; peak memory (tracemalloc: the Python/NumPy heap;
``ru_maxrss``: the whole process, OpenCV included); and, side by side on the same depth maps, a
straightforward implementation of eq. 3–8 that interpolates with
``scipy.interpolate.griddata(method="linear")`` against :func:`ocfn.fusion.fuse`, with their
agreement (max and RMS difference, mm).

Run: ``.venv/bin/python benchmarks/pipeline_speed.py [--repeat 5] [--skip-griddata]
[--second-look]`` (the last adds a configuration with the refinement's second look)
"""

from __future__ import annotations

import argparse
import resource
import time
import tracemalloc

import cv2
import numpy as np
from scipy.interpolate import griddata

from ocfn.calibration import Calibration
from ocfn.fusion import confidence_map, fuse
from ocfn.interpolate import fill_holes
from ocfn.mono import GuidedPrior
from ocfn.pipeline import PipelineOptions, run_pipeline
from ocfn.refine import RefineParams

SIZE = 1200
F_PX = 4401.6
B_MM = 4.0
RAW = (3072, 1300)
ROIS = ((100, 50), (1777, 50))
FUSION_STAGES = ("clean", "fit", "confidence", "smoothing", "interpolation", "blend")


def make_calibration() -> Calibration:
    """The reference rig as a calibration: two ideal views of one raw frame."""
    K = [[F_PX, 0.0, SIZE / 2 - 0.5], [0.0, F_PX, SIZE / 2 - 0.5], [0.0, 0.0, 1.0]]

    def view(x: int, y: int) -> dict:
        return {"roi": [x, y, SIZE, SIZE], "K": K, "dist": [0.0] * 5}

    return Calibration.from_dict(
        {
            "format": "ocfn-calibration/1",
            "raw_size": list(RAW),
            "pixel_pitch_mm": 0.0024,
            "left": view(*ROIS[0]),
            "right": view(*ROIS[1]),
            "R": np.eye(3).tolist(),
            "T": [-B_MM, 0.0, 0.0],
            "metadata": {"depth_range_mm": [200.0, 340.0], "bit_depth": 12},
        }
    )


def _planes():
    """(normal n, offset d with n·P = d, bounds (x0, y0, x1, y1) mm or None, textured)."""
    tilt = np.radians(10.0)
    planes = [(np.array([np.sin(tilt), 0.0, np.cos(tilt)]), 320.0 * np.cos(tilt), None, True)]
    for i, z in enumerate(range(270, 210, -10)):  # far first: nearer cards cover them
        x0, y0 = -32.0 + 5.0 * (5 - i), -28.0 + 4.0 * (5 - i)
        planes.append((np.array([0.0, 0.0, 1.0]), float(z), (x0, y0, x0 + 30.0, y0 + 40.0), True))
    sheet = np.radians(35.0)
    normal = np.array([0.0, np.sin(sheet), np.cos(sheet)])
    planes.append(
        (normal, 280.0 * np.cos(sheet) + np.sin(sheet) * 20.0, (12.0, 8.0, 32.0, 30.0), True)
    )
    planes.append((np.array([0.0, 0.0, 1.0]), 300.0, (18.0, -30.0, 34.0, -14.0), False))
    return planes


def render_view(shift_mm: float, texture: np.ndarray):
    """Ray-cast one rectified view from the camera centre ``(shift_mm, 0, 0)``; image, depth."""
    uu, vv = np.meshgrid(np.arange(SIZE, dtype=np.float64), np.arange(SIZE, dtype=np.float64))
    rays = np.stack([(uu - (SIZE / 2 - 0.5)) / F_PX, (vv - (SIZE / 2 - 0.5)) / F_PX], axis=-1)
    depth = np.full((SIZE, SIZE), np.inf)
    tex = np.zeros((SIZE, SIZE, 2), dtype=np.float32)
    flat = np.zeros((SIZE, SIZE), dtype=bool)
    for index, (normal, offset, bounds, textured) in enumerate(_planes()):
        # ray P = C + t·(x, y, 1) with C = (shift, 0, 0): n·P = d gives t = Z
        denominator = normal[0] * rays[..., 0] + normal[1] * rays[..., 1] + normal[2]
        z = (offset - normal[0] * shift_mm) / denominator
        x = shift_mm + rays[..., 0] * z
        y = rays[..., 1] * z
        hit = (z > 0) & (z < depth)
        if bounds is not None:
            x0, y0, x1, y1 = bounds
            hit &= (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        depth[hit] = z[hit]
        tex[..., 0][hit] = (x[hit] * 30.0 + 211.0 * index) % texture.shape[1]  # 30 texels/mm
        tex[..., 1][hit] = (y[hit] * 30.0 + 137.0 * index) % texture.shape[0]
        flat[hit] = not textured
    image = cv2.remap(
        texture, tex[..., 0], tex[..., 1], cv2.INTER_CUBIC, borderMode=cv2.BORDER_WRAP
    )
    image[flat] = 0.55
    return image, depth.astype(np.float32)


def render_frame(seed: int = 1):
    """The raw 12-bit frame and the true depth of the rectified left view (mm)."""
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.random((2048, 2048)).astype(np.float32), (0, 0), 3.0)
    texture = np.clip((texture - texture.mean()) / texture.std() * 0.18 + 0.5, 0.02, 0.98)
    left, truth = render_view(0.0, texture)
    right, _ = render_view(B_MM, texture)
    frame = np.zeros((RAW[1], RAW[0]), dtype=np.float32)
    for (x, y), image in zip(ROIS, (left, right), strict=True):
        frame[y : y + SIZE, x : x + SIZE] = image
    frame = frame * 3200.0 + 200.0
    frame += rng.normal(0.0, 1.0, frame.shape).astype(np.float32) * np.sqrt(frame) * 0.5
    return np.clip(np.round(frame), 0, 4095).astype(np.uint16), truth


def fuse_griddata(relative: np.ndarray, stereo: np.ndarray, *, shuffle: int | None = None):
    """Straightforward eq. 3–8: griddata-linear Interp everywhere, nearest outside the hull.

    ``shuffle``: seed of a permutation of the input points. The Delaunay triangulation of a
    pixel grid is not unique (four pixels are cocircular), so the order changes the result.
    """
    valid = np.isfinite(stereo)
    x, y = relative[valid].astype(np.float64), stereo[valid].astype(np.float64)
    a = np.sum((x - x.mean()) * (y - y.mean())) / np.sum((x - x.mean()) ** 2)  # eq. 3
    b = y.mean() - a * x.mean()  # eq. 4
    scaled = (a * relative + b).astype(np.float32)  # eq. 5
    certainty = confidence_map(stereo, scaled)  # eq. 6
    weight = cv2.GaussianBlur(certainty, (9, 9), 0)  # eq. 7
    points = np.argwhere(valid)
    values = stereo[valid]
    if shuffle is not None:
        order = np.random.default_rng(shuffle).permutation(values.size)
        points, values = points[order], values[order]
    every = np.argwhere(np.ones_like(valid))
    interp = griddata(points, values, every, method="linear").reshape(stereo.shape)
    outside = np.isnan(interp)
    if outside.any():
        interp[outside] = griddata(points, values, np.argwhere(outside), method="nearest")
    return weight * scaled + (1.0 - weight) * interp  # eq. 8


def _best_timings(frame, cal, options, repeat):
    best: dict[str, float] = {}
    result = None
    for _ in range(repeat):
        result = run_pipeline(frame, cal, options)
        for stage, seconds in result.timings_s.items():
            best[stage] = min(best.get(stage, np.inf), seconds)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per configuration (best kept)")
    parser.add_argument("--skip-griddata", action="store_true", help="skip the 15 s reference")
    parser.add_argument("--second-look", action="store_true",
                        help="also time the refinement's second look (RefineParams.second_look)")
    parser.add_argument(
        "--skip-shuffled", action="store_true", help="skip the griddata rerun on shuffled points"
    )
    args = parser.parse_args()

    print(f"rendering a {SIZE}x{SIZE} px per view scene ...", flush=True)
    frame, truth = render_frame()
    cal = make_calibration()
    run_pipeline(frame, cal, PipelineOptions(refine=False))  # warm-up: rectification maps

    configurations = {
        "guided, no refine": PipelineOptions(mono="guided", refine=False),
        "guided + refine": PipelineOptions(mono="guided", refine=True),
    }
    if args.second_look:
        configurations["+ second look"] = PipelineOptions(
            mono="guided", refine=True, refinement=RefineParams(second_look=True))
    table = {}
    results = {}
    for name, options in configurations.items():
        table[name], results[name] = _best_timings(frame, cal, options, args.repeat)
    stages = list(dict.fromkeys(stage for t in table.values() for stage in t))
    print(
        f"\nper-stage time, ms (best of {args.repeat} runs; fusion mode "
        f"{configurations['guided + refine'].fusion})"
    )
    print(f"{'stage':<16}" + "".join(f"{name:>20}" for name in table))
    for stage in stages:
        print(f"{stage:<16}" + "".join(f"{t.get(stage, 0.0) * 1e3:20.1f}" for t in table.values()))
    print(
        f"{'fusion stages':<16}"
        + "".join(
            f"{sum(t.get(s, 0.0) for s in FUSION_STAGES) * 1e3:20.1f}" for t in table.values()
        )
    )
    print(
        f"{'sum of stages':<16}"
        + "".join(
            f"{sum(v for k, v in t.items() if k != 'total') * 1e3:20.1f}" for t in table.values()
        )
    )
    for name, result in results.items():
        ok = np.isfinite(truth)
        error = np.abs(result.depth[ok] - truth[ok])
        stereo_error = np.abs(result.stereo_depth - truth)[np.isfinite(result.stereo_depth)]
        print(
            f"{name}: stereo on {100 * result.valid_fraction:.1f} %, stereo |error| median "
            f"{np.median(stereo_error):.3f} mm; fused |error| median {np.median(error):.3f} mm, "
            f"mean {error.mean():.3f} mm"
        )

    tracemalloc.start()
    run_pipeline(frame, cal, PipelineOptions(mono="guided", refine=True))
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    max_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(
        f"\npeak memory: tracemalloc {traced_peak / 2**20:.0f} MiB (NumPy/Python heap, one run "
        f"with refinement); ru_maxrss {max_rss_mb:.0f} MiB (whole process, this script)"
    )

    if args.skip_griddata:
        return
    reference = results["guided, no refine"]
    stereo = reference.stereo_depth
    relative = GuidedPrior().predict(reference.rectified_left, stereo_depth=stereo)
    fast_times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        fast = fuse(relative, stereo, mode="paper")
        fast_times.append(time.perf_counter() - t0)
    print(
        f"\neq. 3-8 on the same maps ({100 * np.isnan(stereo).mean():.1f} % holes) ...", flush=True
    )
    t0 = time.perf_counter()
    slow = fuse_griddata(relative, stereo)
    slow_s = time.perf_counter() - t0
    difference = fast.depth.astype(np.float64) - slow
    print(f"{'implementation':<40}{'time, s':>10}")
    print(f"{'griddata linear (straightforward)':<40}{slow_s:10.3f}")
    print(f"{'ocfn.fusion.fuse, mode paper (best)':<40}{min(fast_times):10.4f}")
    print(
        f"speed-up {slow_s / min(fast_times):.0f}x; agreement: max |diff| "
        f"{np.abs(difference).max():.4f} mm, RMS {np.sqrt(np.mean(difference**2)):.5f} mm"
    )
    # away from depth steps (the 9×9 neighbourhood of the filled stereo depth spans <= 1 mm)
    filled = fill_holes(stereo)
    kernel = np.ones((9, 9), np.uint8)
    smooth = (cv2.dilate(filled, kernel) - cv2.erode(filled, kernel)) <= 1.0
    print(
        f"away from depth steps ({100 * smooth.mean():.2f} % of the pixels): max |diff| "
        f"{np.abs(difference[smooth]).max():.4f} mm, RMS "
        f"{np.sqrt(np.mean(difference[smooth] ** 2)):.5f} mm"
    )
    if args.skip_shuffled:
        return
    print("the same griddata implementation on the same points in another order ...", flush=True)
    again = fuse_griddata(relative, stereo, shuffle=0)
    self_difference = again - slow
    print(
        f"griddata vs griddata (shuffled points): max |diff| "
        f"{np.abs(self_difference).max():.4f} mm, RMS "
        f"{np.sqrt(np.mean(self_difference**2)):.5f} mm  (the reference's own spread)"
    )
    stable = np.abs(self_difference) <= 0.01
    print(
        f"where both griddata runs agree within 0.01 mm ({100 * stable.mean():.2f} % of the "
        f"pixels): ocfn vs griddata max |diff| {np.abs(difference[stable]).max():.4f} mm, "
        f"RMS {np.sqrt(np.mean(difference[stable] ** 2)):.5f} mm"
    )


if __name__ == "__main__":
    main()
