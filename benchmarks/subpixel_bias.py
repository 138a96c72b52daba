"""Sub-pixel bias of the stereo disparity: raw SGBM next to the refinement.

A fronto-parallel plane with a blurred random texture is rendered at disparities ``82 + f`` px,
``f = 0.0, 0.1, ..., 0.9`` (82 px is the reference rig at 212.5 mm), exactly: the right view is
the left view shifted by a phase ramp in the Fourier domain, so no interpolation bias is put in
by the renderer. Views are 12-bit, with Gaussian read noise of a few levels (% of full scale).
For each fraction the table gives the mean error (estimate - truth) over the interior, in px,
of SGBM's own sub-pixel value and of :func:`ocfn.refine.refine_disparity`, then the largest
|mean error| over the fractions and the time each step takes on views of the chosen size.

Then planes slanted by 0.1, 0.3 and 0.5 px/px along x and along y (disparity
``82 + f + s·(x - xc)`` or ``... + s·(y - yc)`` on the left view's grid), rendered exactly too:
the right view samples the same band-limited texture at the left positions that map onto its
pixels, ``x_left = (x_right + d(x_left))``, by evaluating the texture's Fourier series there (a
matrix product per view, no interpolation). For these the table gives, per slope, the largest
|mean error| over the fractions, their mean with its standard error (the spread of the
per-fraction means / sqrt(10): on a slant every fraction occurs across the plane, so the
fraction only moves the pattern and the per-fraction means differ by noise), the per-pixel RMS
and the density (share of interior pixels with a refined disparity) at the middle read-noise
level; once refined from SGBM's start, once with :func:`ocfn.refine.slant_start.
refine_with_slant_start` (SGBM on a right view stretched by 2 along x as a second start: at
0.5 px/px along x SGBM's own start fails).

Run: ``.venv/bin/python benchmarks/subpixel_bias.py [--size 1200] [--seeds 2] [--no-slanted]
[--refine NAME=VALUE]``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_settings  # noqa: E402

from ocfn.rectify import StereoGeometry  # noqa: E402
from ocfn.refine import RefineParams, refine_disparity  # noqa: E402
from ocfn.refine.slant_start import refine_with_slant_start  # noqa: E402
from ocfn.stereo import DisparityRange, compute_disparity, disparity_range  # noqa: E402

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


def render_slanted(h: int, w: int, disparity: float, slope: float, axis: str, *,
                   sigma: float = 1.2, noise_pct: float = 0.0, seed: int = 0, pad: int = 64
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """12-bit views of a plane slanted by ``slope`` px/px along ``axis`` ("x" or "y"), exact.

    The left view's disparity is ``disparity + slope * (x - xc)`` (or ``(y - yc)``); returns the
    left view, the right view and that truth. The texture is the blurred white noise of
    :func:`render_plane` as a Fourier series along x per row, evaluated at the left positions
    ``x = (x_r + disparity - s xc + s_y (y - yc)) / (1 - s_x)`` seen by the right pixels.
    """
    rng = np.random.default_rng(seed)
    wide = w + 2 * pad
    tex = rng.standard_normal((h, wide))
    fx = np.fft.fftfreq(wide) * 2 * np.pi
    fy = np.fft.fftfreq(h) * 2 * np.pi
    spectrum = np.fft.fft2(tex) * np.exp(-0.5 * sigma ** 2 * (fx[None, :] ** 2 + fy[:, None] ** 2))
    rows = np.fft.ifft(spectrum, axis=0)  # (h, kx): each row's spectrum along x
    sx, sy = (slope, 0.0) if axis == "x" else (0.0, slope)
    xc, yc = (w - 1) / 2, (h - 1) / 2
    yy = np.arange(h, dtype=np.float64)[:, None]
    xx = np.arange(w, dtype=np.float64)[None, :]
    truth = disparity + sx * (xx - xc) + sy * (yy - yc)

    def series(offset: np.ndarray, scale: float) -> np.ndarray:
        # texture at x_pad = pad + scale * x + offset(y), summed over the frequencies
        phase_rows = rows * np.exp(1j * fx[None, :] * (pad + offset))
        basis = np.exp(1j * fx[:, None] * (scale * np.arange(w)[None, :]))
        return (phase_rows @ basis).real / wide

    left = series(np.zeros((h, 1)), 1.0)
    right = series((disparity - sx * xc + sy * (yy - yc)) / (1 - sx), 1 / (1 - sx))
    full = 4095
    scale = full / 8 / left.std()
    out = []
    for im in (left, right):
        im = full / 2 + im * scale + rng.normal(0, noise_pct / 100 * full, im.shape)
        out.append(np.clip(np.round(im), 0, full).astype(np.uint16))
    return out[0], out[1], truth.astype(np.float32) + np.zeros((h, w), np.float32)


def slanted_case(n: int, frac: float, slope: float, axis: str, noise: float, *, seed: int):
    """One slanted plane at 82 + ``frac`` px (:func:`render_slanted`, n × n views): the views, the
    true disparity, SGBM's search and start, and the interior scored (where the match lies in
    the right view, right of the columns where SGBM's search leaves the image)."""
    left, right, truth = render_slanted(n, n, 82.0 + frac, slope, axis, noise_pct=noise,
                                        seed=seed)
    lo = int(np.floor(truth.min())) - 4
    num = 16 * int(np.ceil((truth.max() + 4 - lo + 1) / 16))
    search = DisparityRange(lo, num)
    sgbm = compute_disparity(left, right, search)
    xs = np.arange(n)[None, :]
    core = (xs - truth >= 12) & (xs >= lo + num) & (xs < n - 24)
    core[:24] = core[-24:] = False
    core[:, :24] = False
    return left, right, truth, search, sgbm, core


def slanted_table(size: int, seeds: int, noise: float, params: RefineParams) -> None:
    """Per slope and axis: the largest |mean error| over the fractions and the density, from
    SGBM's start and with the stretched start of :mod:`ocfn.refine.slant_start`."""
    n = min(size, 320)
    fracs = np.round(np.arange(0.0, 1.0, 0.1), 1)
    print(f"\nslanted planes, {n}x{n} px views, read noise {noise:.2f} % of full scale "
          "(bias: largest |mean error| over the fractions 0.0-0.9, and the mean over them ± its "
          "standard error; density: refined share of the interior where SGBM can answer)")
    print("                         ----- refined from SGBM's start ------   "
          "---- with the stretched start (k = 2) ----")
    print("slope px/px  axis  SGBM max|bias|  max|bias|  mean ± s.e.           RMS  density %"
          "   max|bias|  mean ± s.e.           RMS  density %")
    for slope in (0.1, 0.3, 0.5):
        for axis in ("x", "y"):
            raw_b: list[float] = []
            runs: dict[str, dict[str, list[float]]] = {
                key: {"bias": [], "dens": [], "rms": []} for key in ("sgbm", "slant")}
            for frac in fracs:
                raw_e: list[float] = []
                errs: dict[str, list[float]] = {"sgbm": [], "slant": []}
                for seed in range(seeds):
                    left, right, truth, search, sgbm, core = slanted_case(
                        n, frac, slope, axis, noise, seed=1000 * seed + int(frac * 10) + 7)
                    answers = {"sgbm": refine_disparity(left, right, sgbm, params),
                               "slant": refine_with_slant_start(left, right, sgbm, search, params)}
                    raw_e.append(float(np.nanmean((sgbm - truth)[core])))
                    for key, refined in answers.items():
                        err = (refined - truth)[core]
                        errs[key].append(float(np.nanmean(err)) if np.isfinite(err).any()
                                         else np.nan)
                        runs[key]["dens"].append(float(np.isfinite(err).mean()))
                        runs[key]["rms"].append(float(np.sqrt(np.nanmean(err ** 2)))
                                                if np.isfinite(err).any() else np.nan)
                raw_b.append(float(np.mean(raw_e)))
                for key in errs:
                    runs[key]["bias"].append(float(np.mean(errs[key])))
            line = f"{slope:11.1f}  {axis:>4s}  {np.max(np.abs(raw_b)):14.4f}"
            for key in ("sgbm", "slant"):
                bias = np.asarray(runs[key]["bias"])
                se = np.std(bias, ddof=1) / np.sqrt(bias.size)
                line += (f"  {np.max(np.abs(bias)):9.5f}  {np.mean(bias):+9.5f} ± {se:7.5f}"
                         f"  {np.nanmean(runs[key]['rms']):8.4f}"
                         f"  {100 * np.mean(runs[key]['dens']):9.1f}")
            print(line, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=600, help="view side in px (default 600)")
    ap.add_argument("--seeds", type=int, default=2, help="textures averaged per fraction")
    ap.add_argument("--noise", type=float, nargs="*", default=[0.0, 0.25, 0.5, 1.0],
                    help="read noise levels, %% of full scale")
    ap.add_argument("--no-slanted", action="store_true", help="skip the slanted planes")
    ap.add_argument("--no-fronto", action="store_true", help="skip the fronto-parallel planes")
    bench_settings.add_arguments(ap, verify=False)
    args = ap.parse_args(argv)
    n = args.size
    search = disparity_range(GEOMETRY)  # the product's default working range, 150-500 mm
    core = (slice(20, -20), slice(search.max_disparity + 10, -20))
    params = bench_settings.build(RefineParams, args.refine, "refine")
    fracs = np.round(np.arange(0.0, 1.0, 0.1), 1)
    t_sgbm, t_ref = [], []
    print(f"views {n}x{n} px, SGBM search {search.min_disparity}..{search.max_disparity} px, "
          f"refinement {params}")
    summary = []
    for noise in ([] if args.no_fronto else args.noise):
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
    if t_sgbm:
        print(f"\nmedian time per pair ({n}x{n}): SGBM {1000 * np.median(t_sgbm):.0f} ms, "
              f"refinement {1000 * np.median(t_ref):.0f} ms")
    if not args.no_slanted:
        noises = sorted(args.noise)
        slanted_table(n, args.seeds, noises[len(noises) // 2], params)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
