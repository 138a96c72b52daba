"""The refinement's pre-filter on slanted planes: alike on both views, or following the warp.

The refinement pre-filters both views alike (a σ = 1 px Gaussian, then the 15 px box mean
subtracted: ``ocfn.refine.prefilter``). On a plane slanted by ``g`` px/px the right view is the
left one warped: compressed by ``1 − g`` along x (slant along x) or sheared by ``g`` (slant along
y), and a filter applied alike to both views does not commute with that warp. This benchmark
compares, on the slanted planes of ``benchmarks/subpixel_bias.py`` (the same renderer, 320²
views, read noise 0.5 %, one texture per fraction 0.0–0.9), the refinement from SGBM's start
with

* **alike**: today's pre-filter on both views;
* **warped**: the left view as today, the right view with the same kernels mapped through the
  plane's warp (the Gaussian and the box resampled at the left-view offsets each right-view
  offset stands for; the box supersampled 8 × 8). It uses the plane's *true* slope: it measures
  what a pre-filter that follows the warp can give, not a method; a method would take the slope
  from the start disparities.

Printed per slope and axis: the largest |mean error| over the fractions, the mean, the density
and the RMS. 0.5 px/px along x is left out (SGBM gives no start there; ``slant_start`` does).

    python benchmarks/slant_prefilter.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from subpixel_bias import slanted_case  # noqa: E402

from ocfn.refine import RefineParams, refine_disparity  # noqa: E402
from ocfn.refine.prefilter import prefilter  # noqa: E402


def _to_left(u: np.ndarray, v: np.ndarray, g: float, axis: str) -> tuple[np.ndarray, np.ndarray]:
    """The left-view offsets that right-view offsets (u, v) stand for on a plane slanted by g."""
    return (u / (1.0 - g), v) if axis == "x" else (u + g * v, v)


def warped_prefilter(image: np.ndarray, g: float, axis: str, *, sigma: float = 1.0,
                     box: int = 15) -> np.ndarray:
    """The refinement's pre-filter with its kernels mapped through the slant's warp."""
    img = image.astype(np.float32)
    half = box
    v, u = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
    ul, vl = _to_left(u, v, g, axis)
    gauss = np.exp(-(ul ** 2 + vl ** 2) / (2.0 * sigma ** 2))
    out = cv2.filter2D(img, -1, (gauss / gauss.sum()).astype(np.float32),
                       borderType=cv2.BORDER_REFLECT)
    ss = 8
    hits = np.zeros_like(u)
    for a in range(ss):
        for b in range(ss):
            su, sv = _to_left(u - 0.5 + (a + 0.5) / ss, v - 0.5 + (b + 0.5) / ss, g, axis)
            hits += (np.abs(su) <= box / 2) & (np.abs(sv) <= box / 2)
    mean = cv2.filter2D(out, -1, (hits / hits.sum()).astype(np.float32),
                        borderType=cv2.BORDER_REFLECT)
    return out - mean


def main() -> int:
    n, params = 320, RefineParams()
    fracs = np.round(np.arange(0.0, 1.0, 0.1), 1)
    print(f"slanted planes, {n}x{n} px, read noise 0.5 %, refined from SGBM's start "
          "(max|bias| and mean over the fractions 0.0-0.9, px)\n")
    print("| slope px/px | axis | pre-filter | max\\|bias\\| | mean | density % | RMS |")
    print("| ---: | --- | --- | ---: | ---: | ---: | ---: |")
    for slope in (0.1, 0.3, 0.5):
        for axis in ("x", "y"):
            if slope == 0.5 and axis == "x":
                continue
            rows: dict[str, list[tuple[float, float, float]]] = {"alike": [], "warped": []}
            for frac in fracs:
                left, right, truth, _, sgbm, core = slanted_case(n, frac, slope, axis, 0.5,
                                                                 seed=int(frac * 10) + 7)
                answers = {
                    "alike": refine_disparity(left, right, sgbm, params),
                    "warped": refine_disparity(prefilter(left),
                                               warped_prefilter(right, slope, axis), sgbm,
                                               params, prefiltered=True)}
                for key, refined in answers.items():
                    err = (refined - truth)[core]
                    rows[key].append((float(np.nanmean(err)), float(np.isfinite(err).mean()),
                                      float(np.sqrt(np.nanmean(err ** 2)))))
            for key, values in rows.items():
                a = np.array(values)
                print(f"| {slope:.1f} | {axis} | {key} | {np.max(np.abs(a[:, 0])):.4f} | "
                      f"{a[:, 0].mean():+.4f} | {100 * a[:, 1].mean():.1f} | "
                      f"{a[:, 2].mean():.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
