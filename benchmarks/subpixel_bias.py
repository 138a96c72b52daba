"""Sub-pixel bias of the stereo disparity: raw SGBM next to the refinement.

A fronto-parallel plane with a blurred random texture is rendered at disparities ``82 + f`` px,
``f = 0.0, 0.1, ..., 0.9`` (82 px is the reference rig at 212.5 mm), exactly: the right view is
the left view shifted by a phase ramp in the Fourier domain, so no interpolation bias is put in
by the renderer. Views are 12-bit, with Gaussian read noise of a few levels (% of full scale).
For each fraction the table gives the mean error (estimate - truth) over the interior, in px,
of SGBM's own sub-pixel value and of :func:`ocfn.refine.refine_disparity`, then the largest
|mean error| over the fractions and the time each step takes on views of the chosen size.

Run: ``.venv/bin/python benchmarks/subpixel_bias.py [--size 1200] [--seeds 2]``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ocfn.rectify import StereoGeometry  # noqa: E402
from ocfn.refine import RefineParams, refine_disparity  # noqa: E402
from ocfn.stereo import compute_disparity, disparity_range  # noqa: E402

# The reference rig (ARCHITECTURE §2): f ~ 10.4 mm image distance / 2.4 µm pixels, B = 4 mm.
GEOMETRY = StereoGeometry(size=(1200, 1200), fx_px=4333.3, baseline_mm=4.0, doffs_px=0.0,
                          P1=np.zeros((3, 4)), P2=np.zeros((3, 4)))


def render_plane(h: int, w: int, disparity: float, *, sigma: float = 1.2, noise_pct: float = 0.0,
                 seed: int = 0, pad: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """12-bit uint16 views of a textured fronto-parallel plane at ``disparity`` px (exact).

    The texture is white noise blurred by a Gaussian of ``sigma`` px (a stand-in for the
    lens's point-spread function); ``right(x) = left(x + disparity)``.
    """
    rng = np.random.default_rng(seed)
    wide = w + 2 * pad
    tex = rng.standard_normal((h, wide))
    fx = np.fft.rfftfreq(wide) * 2 * np.pi
    fy = np.fft.fftfreq(h) * 2 * np.pi
    spectrum = np.fft.rfft2(tex) * np.exp(-0.5 * sigma ** 2 * (fx[None, :] ** 2 + fy[:, None] ** 2))
    left = np.fft.irfft2(spectrum, s=(h, wide))
    right = np.fft.irfft2(spectrum * np.exp(1j * fx[None, :] * disparity), s=(h, wide))
    full = 4095
    scale = full / 8 / left.std()
    out = []
    for im in (left, right):
        im = full / 2 + im * scale + rng.normal(0, noise_pct / 100 * full, im.shape)
        out.append(np.clip(np.round(im), 0, full).astype(np.uint16)[:, pad:pad + w])
    return out[0], out[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=600, help="view side in px (default 600)")
    ap.add_argument("--seeds", type=int, default=2, help="textures averaged per fraction")
    ap.add_argument("--noise", type=float, nargs="*", default=[0.0, 0.25, 0.5, 1.0],
                    help="read noise levels, %% of full scale")
    args = ap.parse_args(argv)
    n = args.size
    search = disparity_range(GEOMETRY)  # the product's default working range, 150-500 mm
    core = (slice(20, -20), slice(search.max_disparity + 10, -20))
    params = RefineParams()
    fracs = np.round(np.arange(0.0, 1.0, 0.1), 1)
    t_sgbm, t_ref = [], []
    print(f"views {n}x{n} px, SGBM search {search.min_disparity}..{search.max_disparity} px, "
          f"refinement {params}")
    summary = []
    for noise in args.noise:
        raw_rows, ref_rows, spread = [], [], []
        for frac in fracs:
            raw_e, ref_e = [], []
            for seed in range(args.seeds):
                true = 82.0 + frac
                left, right = render_plane(n, n, true, noise_pct=noise, seed=1000 * seed + int(
                    frac * 10))
                t0 = time.perf_counter()
                sgbm = compute_disparity(left, right, search)
                t1 = time.perf_counter()
                refined = refine_disparity(left, right, sgbm, params)
                t2 = time.perf_counter()
                t_sgbm.append(t1 - t0)
                t_ref.append(t2 - t1)
                raw_e.append(np.nanmean(sgbm[core]) - true)
                ref_e.append(np.nanmean(refined[core]) - true)
                spread.append(np.nanstd(refined[core]))
            raw_rows.append(np.mean(raw_e))
            ref_rows.append(np.mean(ref_e))
        print(f"\nread noise {noise:.2f} % of full scale (per-pixel std of the refined disparity "
              f"{np.mean(spread):.4f} px)")
        print("fraction      " + " ".join(f"{f:>8.1f}" for f in fracs) + "   max|bias|")
        print("SGBM [px]     " + " ".join(f"{e:+8.4f}" for e in raw_rows)
              + f"   {np.max(np.abs(raw_rows)):.4f}")
        print("refined [px]  " + " ".join(f"{e:+8.4f}" for e in ref_rows)
              + f"   {np.max(np.abs(ref_rows)):.4f}")
        summary.append((noise, np.max(np.abs(raw_rows)), np.max(np.abs(ref_rows))))
    print("\nnoise %   SGBM max|bias| px   refined max|bias| px")
    for noise, raw, ref in summary:
        print(f"{noise:7.2f}   {raw:17.4f}   {ref:20.5f}")
    print(f"\nmedian time per pair ({n}x{n}): SGBM {1000 * np.median(t_sgbm):.0f} ms, "
          f"refinement {1000 * np.median(t_ref):.0f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
