"""Time to render one raw frame (both 1200×1200 views, 3072×1300 sensor) on the virtual rig.

For each scene: the first capture (which also builds the textures and the per-pixel ray tables,
once per rig), then ``--repeat`` further captures, each timed whole (placement, ray casting of
both views, vignetting, depth-dependent PSF, halo, sensor noise and quantisation, and the
ground-truth ray cast) and split into the noise-free render and the sensor exposure. The
machine may be shared: run it a few times and take the best.

    python benchmarks/render_time.py [--repeat 5] [--scenes cards ...] [--save-images DIR]

``--save-images`` also writes each scene's first frame, 8-bit and downscaled 3×, as
``DIR/<scene>.png`` (the pictures in ``docs/images/``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np


def save_preview(frame: np.ndarray, path: Path, *, factor: int = 3,
                 black_dn: float = 64.0) -> None:
    """A 12-bit raw frame as an 8-bit PNG, ``factor`` times smaller, gamma 1/2.2 for display."""
    small = cv2.resize(frame.astype(np.float32), (frame.shape[1] // factor,
                                                  frame.shape[0] // factor),
                       interpolation=cv2.INTER_AREA)
    scaled = np.clip((small - black_dn) / (4095.0 - black_dn), 0.0, 1.0) ** (1 / 2.2)
    cv2.imwrite(str(path), np.rint(scaled * 255).astype(np.uint8))


def main(argv: list[str] | None = None) -> int:
    from inspection.cameras import VirtualRig
    from inspection.cameras.virtual import SCENE_NAMES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--scenes", nargs="*", default=list(SCENE_NAMES))
    parser.add_argument("--save-images", type=Path, default=None, metavar="DIR")
    args = parser.parse_args(argv)
    if args.save_images:
        args.save_images.mkdir(parents=True, exist_ok=True)
    print("| scene | first capture s | capture best s | capture median s | render best s "
          "| expose best s |")
    print("|---|---:|---:|---:|---:|---:|")
    for scene in args.scenes:
        rig = VirtualRig(scene, seed=1)
        t0 = time.perf_counter()
        cap = rig.capture()
        first = time.perf_counter() - t0
        if args.save_images:
            save_preview(cap.frame, args.save_images / f"{scene}.png",
                         black_dn=rig.sensor.black_level_dn)
        whole, render, expose = [], [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            rig.capture()
            whole.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            irradiance, _, _ = rig.render()
            t1 = time.perf_counter()
            rig.sensor.expose(irradiance, exposure_ms=rig.exposure_ms, gain=rig.gain,
                              rng=rig._rng)
            t2 = time.perf_counter()
            render.append(t1 - t0)
            expose.append(t2 - t1)
        print(f"| {scene} | {first:.2f} | {min(whole):.3f} | {statistics.median(whole):.3f} | "
              f"{min(render):.3f} | {min(expose):.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
