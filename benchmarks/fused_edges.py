"""Fattening at occluding edges: how far a depth map carries a nearer card onto what lies behind.

Renders the virtual rig's card scene (seeded), runs the pipeline and, for each card, finds the
card as a depth layer would (the pixels within ``--band`` mm of the card's true depth, opened
with a 5 × 5 square like ``inspection.analysis.fitting.find_layers``, the connected pieces that
overlap the card). The pixels of those pieces that the truth puts on a farther surface are the
fattening; each is scored by its distance (px) to the card's true outline. Printed per card
and map (fused ``depth``, stereo ``stereo_depth``): the 99th percentile and the largest
distance, and the count of fattened pixels. The truth is used to score, never to find or tune.

    .venv/bin/python benchmarks/fused_edges.py [--seed 1] [--band 2.5] [--fusion MODE]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

CARDS = ("8", "9", "10", "J", "Q", "K")


def fattening_px(depth: np.ndarray, truth_mm: np.ndarray, card: np.ndarray, *,
                 band_mm: float = 2.5) -> np.ndarray:
    """Distances (px) to the card's true outline of the pixels a depth map fattens it onto.

    Parameters
    ----------
    depth : ndarray, shape (H, W), float32, mm
        The map scored, NaN where none.
    truth_mm : ndarray, shape (H, W), mm
        True depth.
    card : ndarray, shape (H, W), bool
        The card's true mask.
    band_mm : float
        A pixel reads as the card when within this many mm of the card's true (median) depth.

    Returns
    -------
    ndarray, float
        One distance per fattened pixel (empty when none).
    """
    import cv2
    from scipy import ndimage

    card_mm = float(np.median(truth_mm[card]))
    finite = np.isfinite(depth)
    reads = finite & (np.abs(np.where(finite, depth, 0.0) - card_mm) <= band_mm)
    reads = cv2.morphologyEx(reads.astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
    count, labels = cv2.connectedComponents(reads, connectivity=4)
    touching = np.unique(labels[card & (labels > 0)])
    piece = np.isin(labels, touching) & (labels > 0)
    behind = ~card & (truth_mm > card_mm + band_mm)
    distance = ndimage.distance_transform_edt(~card)
    return distance[piece & behind]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--band", type=float, default=2.5, help="mm: a pixel reads as the card")
    parser.add_argument("--fusion", default=None, help="fusion mode (default: the pipeline's)")
    args = parser.parse_args(argv)

    from inspection.cameras import VirtualRig
    from ocfn.pipeline import PipelineOptions, run_pipeline

    rig = VirtualRig("cards", seed=args.seed)
    cap = rig.capture()
    options = {"depth_range_mm": (200.0, 340.0)}
    if args.fusion:
        options["fusion"] = args.fusion
    result = run_pipeline(cap.frame, rig.calibration, PipelineOptions(**options))
    truth = cap.truth
    names = {name: label for label, name in truth.label_names.items()}
    print(f"cards scene, seed {args.seed}, band {args.band} mm: fattening beyond each card's true"
          " outline, px (99th percentile / largest / pixels)\n")
    print("| card | fused p99 | fused max | fused px | stereo p99 | stereo max | stereo px |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    worst = {"fused": 0.0, "stereo": 0.0}
    for name in CARDS:
        card = truth.labels == names[name]
        cells = []
        for key, depth in (("fused", result.depth), ("stereo", result.stereo_depth)):
            d = fattening_px(depth, truth.depth_mm, card, band_mm=args.band)
            p99 = float(np.percentile(d, 99)) if d.size else 0.0
            top = float(d.max()) if d.size else 0.0
            worst[key] = max(worst[key], p99)
            cells += [f"{p99:.0f}", f"{top:.0f}", f"{d.size}"]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"\nworst card, 99th percentile: fused {worst['fused']:.0f} px, stereo "
          f"{worst['stereo']:.0f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
