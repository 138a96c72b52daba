"""The refinement's pre-filter on slanted planes: alike on both views, or following the warp.

The refinement pre-filters both views (a σ = 1 px Gaussian, then the 15 px box mean
subtracted: ``ocfn.refine.prefilter``). On a plane slanted by ``g`` px/px the right view is the
left one warped: compressed by ``1 − g`` along x (slant along x) or sheared by ``g`` (slant along
y), and a filter applied alike to both views does not commute with that warp. This benchmark
compares, on the slanted planes of ``benchmarks/subpixel_bias.py`` (the same renderer, 320²
views, read noise 0.5 %, one texture per fraction 0.0–0.9), the refinement from SGBM's start
with

* **alike**: the pre-filter alike on both views and the plane where the start's spread asks for
  it (``RefineParams(warp_step=None, plane_slope=None)``: the refinement before slope bins);
* **binned** (the default): the first pass's slopes give the plane where they exceed
  ``plane_slope`` and, from ``warp_from`` up, a right view pre-filtered with the kernels of the
  slope's bin (``ocfn.refine.prefilter.warped_prefilter``);
* **true slope**: the right view pre-filtered with the kernels of the plane's *true* slope
  everywhere (an upper bound for any method that has to find the slope; no plane added).

Printed per slope and axis: the largest |mean error| over the fractions, the mean, the density
and the RMS; then a curved surface (a paraboloid, slopes up to ±0.4 px/px: many slope bins) with
the refinement's time, alike and binned. 0.5 px/px along x is left out (SGBM gives no start
there; ``slant_start`` does).

    python benchmarks/slant_prefilter.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from subpixel_bias import slanted_case  # noqa: E402

from ocfn.refine import RefineParams, refine_disparity  # noqa: E402
from ocfn.refine.prefilter import prefilter, warped_prefilter  # noqa: E402


def main() -> int:
    n = 320
    alike = RefineParams(warp_step=None, plane_slope=None)
    fracs = np.round(np.arange(0.0, 1.0, 0.1), 1)
    print(f"slanted planes, {n}x{n} px, read noise 0.5 %, refined from SGBM's start "
          "(max|bias| and mean over the fractions 0.0-0.9, px)\n")
    print("| slope px/px | axis | pre-filter | max\\|bias\\| | mean | density % | RMS |")
    print("| ---: | --- | --- | ---: | ---: | ---: | ---: |")
    for slope in (0.1, 0.3, 0.5):
        for axis in ("x", "y"):
            if slope == 0.5 and axis == "x":
                continue
            rows: dict[str, list[tuple[float, float, float]]] = {
                "alike": [], "binned": [], "true slope": []}
            gx, gy = (slope, 0.0) if axis == "x" else (0.0, slope)
            for frac in fracs:
                left, right, truth, _, sgbm, core = slanted_case(n, frac, slope, axis, 0.5,
                                                                 seed=int(frac * 10) + 7)
                answers = {
                    "alike": refine_disparity(left, right, sgbm, alike),
                    "binned": refine_disparity(left, right, sgbm),
                    "true slope": refine_disparity(prefilter(left),
                                                   warped_prefilter(right, gx, gy), sgbm,
                                                   alike, prefiltered=True)}
                for key, refined in answers.items():
                    err = (refined - truth)[core]
                    rows[key].append((float(np.nanmean(err)), float(np.isfinite(err).mean()),
                                      float(np.sqrt(np.nanmean(err ** 2)))))
            for key, values in rows.items():
                a = np.array(values)
                print(f"| {slope:.1f} | {axis} | {key} | {np.max(np.abs(a[:, 0])):.4f} | "
                      f"{a[:, 0].mean():+.4f} | {100 * a[:, 1].mean():.1f} | "
                      f"{a[:, 2].mean():.3f} |")
    curved()
    return 0


def curved(n: int = 600) -> None:
    """A paraboloid whose slopes reach ±0.4 px/px at the view's edges (many slope bins): the
    error over the interior and the refinement's time (best of 4), alike and binned."""
    from ocfn.refine import refine_with_mask
    from ocfn.stereo import DisparityRange, compute_disparity
    from tests.helpers.textures import render_surface

    c, k = n / 2, 0.4 / (n / 2)

    def surface(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # flat beyond the view, so that the renderer's fixed point (right pixels that see
        # points off the left view) stays a contraction
        u, v = np.clip(x, 0, n - 1) - c, np.clip(y, 0, n - 1) - c
        return 60.0 + 0.5 * k * (u * u + v * v)

    left, right, truth = render_surface(n, n, surface, np.random.default_rng(1))
    lo = int(np.floor(truth.min())) - 4
    sgbm = compute_disparity(left, right, DisparityRange(
        lo, 16 * int(np.ceil((truth.max() + 5 - lo) / 16))))
    print(f"\nparaboloid, {n}x{n} px, slopes up to ±0.4 px/px (curvature {k:.5f} px/px²; the "
          "first-order window's own bias is the curvature times its second moment)\n")
    print("| pre-filter | mean | RMS | density % | refinement time |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for key, params in (("alike", RefineParams(warp_step=None, plane_slope=None)),
                        ("binned", RefineParams())):
        times = []
        for _ in range(4):
            began = time.perf_counter()
            refined, _ = refine_with_mask(left, right, sgbm, params)
            times.append(time.perf_counter() - began)
        err = (refined - truth)[60:-60, 60:-60]
        print(f"| {key} | {np.nanmean(err):+.4f} | {np.sqrt(np.nanmean(err ** 2)):.3f} | "
              f"{100 * np.isfinite(err).mean():.1f} | {1000 * min(times):.0f} ms |")


if __name__ == "__main__":
    sys.exit(main())
