"""Accuracy of the fusion modes (``paper``, ``inverse``, ``robust``) against the true depth.

The stereo depth is the product's own (SGBM + refinement + cleaning on the rendered scene of
``pipeline_speed.py``: 1200×1200 px, 220–340 mm, occlusions and a textureless patch). Three
priors are fused with it:

``guided``
    the embedded prior (depth-like), computed from that stereo depth and the image;
``DA-like``
    a simulated Depth Anything output: the true *inverse* depth under an unknown affine map
    (``R = 900/Z + 0.4``), blurred at depth edges (Gaussian, 2 px), with a smooth 2 % gain
    distortion across the view and 0.5 % noise; and the same with 5 % of the stereo pixels
    pulled 5–40 mm nearer (gross one-sided mismatches, as a repetitive texture produces);
``DA-like, deep``
    the same prior on a scene scaled to 220–700 mm, where a depth-space fit of an inverse-depth
    prior is far from right.

For each prior and mode: the scale fit, and the fused depth's mean and 95th-percentile absolute
error over every pixel and over the stereo holes (where the prior decides), in mm.

Run: ``.venv/bin/python benchmarks/fusion_modes.py``
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from pipeline_speed import make_calibration, render_frame

from ocfn.fusion import FUSION_MODES, fuse
from ocfn.mono import GuidedPrior
from ocfn.pipeline import PipelineOptions, run_pipeline


def da_like_prior(truth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A simulated affine-invariant inverse depth with blur, smooth distortion and noise."""
    height, width = truth.shape
    inverse = 900.0 / truth.astype(np.float64) + 0.4
    inverse = cv2.GaussianBlur(inverse, (0, 0), 2.0)
    yy, xx = np.mgrid[0:height, 0:width] / max(height, width)
    gain = 1.0 + 0.02 * np.sin(2.1 * xx + 0.7) * np.cos(1.7 * yy)
    noisy = inverse * gain * (1.0 + 0.005 * rng.standard_normal(truth.shape))
    return noisy.astype(np.float32)


def with_mismatches(stereo: np.ndarray, rng: np.random.Generator, fraction=0.05) -> np.ndarray:
    """A copy of ``stereo`` with ``fraction`` of its pixels pulled nearer by 5–40 mm.

    One-sided, like the false matches of a repetitive texture one period off.
    """
    out = stereo.copy()
    valid = np.flatnonzero(np.isfinite(out))
    chosen = rng.choice(valid, size=int(fraction * valid.size), replace=False)
    out.ravel()[chosen] -= rng.uniform(5.0, 40.0, chosen.size).astype(np.float32)
    return out


def report(name: str, prior: np.ndarray, kind: str, stereo: np.ndarray, truth: np.ndarray):
    holes = np.isnan(stereo)
    print(f"\n{name}  (kind {kind}; stereo on {100 * (1 - holes.mean()):.1f} % of the pixels)")
    print(f"{'mode':<9}{'a':>12}{'b':>12}{'mean':>9}{'p95':>9}{'holes mean':>12}{'holes p95':>11}")
    rows = {}
    for mode in FUSION_MODES:
        result = fuse(prior, stereo, mode=mode, kind=kind)
        error = np.abs(result.depth - truth)
        hole_error = error[holes]
        rows[mode] = float(error.mean())
        print(
            f"{mode:<9}{result.fit.a:12.5g}{result.fit.b:12.5g}{error.mean():9.3f}"
            f"{np.percentile(error, 95):9.3f}{hole_error.mean():12.3f}"
            f"{np.percentile(hole_error, 95):11.3f}"
        )
    return rows


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()
    rng = np.random.default_rng(3)
    frame, truth = render_frame()
    result = run_pipeline(frame, make_calibration(), PipelineOptions(mono="none", refine=True))
    stereo = result.stereo_depth
    stereo_error = np.abs(stereo - truth)[np.isfinite(stereo)]
    print(
        f"stereo depth: {100 * result.valid_fraction:.1f} % of the pixels, |error| mean "
        f"{stereo_error.mean():.3f} mm, median {np.median(stereo_error):.3f} mm "
        "(errors in mm, fused depth against the rendered truth)"
    )
    totals: dict[str, float] = dict.fromkeys(FUSION_MODES, 0.0)

    guided = GuidedPrior().predict(result.rectified_left, stereo_depth=stereo)
    for mode, mean in report("guided prior", guided, "depth", stereo, truth).items():
        totals[mode] += mean
    da = da_like_prior(truth, rng)
    for mode, mean in report("DA-like prior", da, "inverse_depth", stereo, truth).items():
        totals[mode] += mean
    noisy = with_mismatches(stereo, rng)
    for mode, mean in report(
        "DA-like prior, 5 % stereo mismatches", da, "inverse_depth", noisy, truth
    ).items():
        totals[mode] += mean
    # the same geometry stretched in depth: 220 mm stays, 340 mm becomes 700 mm
    deep_truth = (220.0 + (truth - 220.0) * 4.0).astype(np.float32)
    deep_stereo = (220.0 + (stereo - 220.0) * 4.0).astype(np.float32)
    deep_prior = da_like_prior(deep_truth, rng)
    for mode, mean in report(
        "DA-like prior, deep scene (220-700 mm)",
        deep_prior,
        "inverse_depth",
        deep_stereo,
        deep_truth,
    ).items():
        totals[mode] += mean
    print(
        "\nsum of the mean errors over the four cases, mm: "
        + ", ".join(f"{mode} {total:.3f}" for mode, total in totals.items())
    )
    print(f"lowest: {min(totals, key=totals.get)}")


if __name__ == "__main__":
    main()
