"""Fingerprint of the depth maps on the virtual rig: a SHA-256 per scene and prior, and one total.

A refactor that must not change behaviour is checked by running this before and after: the
fused depth, the stereo depth, the disparity and the confidence of three seeded scenes (with the
guided prior and with none, the recipes' depth ranges, and one scene with the automatic range)
must hash the same, bit for bit. It measures identity, not accuracy (``rig_depth.py`` does that).

    python benchmarks/depth_fingerprint.py
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

from inspection.cameras import VirtualRig
from ocfn.pipeline import PipelineOptions, run_pipeline

#: scene -> depth search range in mm (None: the automatic range); the recipes give these ranges
SCENES: list[tuple[str, tuple[float, float] | None]] = [
    ("resolution-target", (195.0, 240.0)),
    ("cards", (200.0, 340.0)),
    ("inclined-sheet", (190.0, 400.0)),
    ("cards", None),
]


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()
    total = hashlib.sha256()
    for scene, depth_range in SCENES:
        rig = VirtualRig(scene, seed=1)
        frame = rig.capture().frame
        for mono in ("guided", "none"):
            options = PipelineOptions(depth_range_mm=depth_range or "auto", mono=mono)
            result = run_pipeline(frame, rig.calibration, options)
            digest = hashlib.sha256()
            for array in (result.depth, result.stereo_depth, result.disparity, result.confidence):
                data = np.ascontiguousarray(array).tobytes()
                digest.update(data)
                total.update(data)
            label = "auto" if depth_range is None else f"{depth_range[0]:g}-{depth_range[1]:g} mm"
            print(f"{scene:18s} {label:14s} {mono:7s} {digest.hexdigest()[:16]}", flush=True)
    print(f"total {total.hexdigest()}")


if __name__ == "__main__":
    main()
