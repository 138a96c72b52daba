"""The 30 µm sweep on different target prints: does the result depend on the renderer's texture?

Runs ``recipes/resolution-30um.toml`` (or ``--recipe``) as ``ocfn run`` does, once per target
print, with the panel's texture replaced through the recipe's ``[rig.camera.vary]``:

``chessboard-0.015``
    the bundled target: 4 mm chessboard squares with printed speckle, 0.015 mm texels;
``chessboard-0.03``
    the same print sampled at 0.03 mm texels (0.6 px at 212.5 mm);
``speckle``
    a random speckle print (``noise``: two octaves of random blotches, 1 mm and 0.25 mm);
``natural``
    a print with natural images' statistics (``natural``: amplitude falling as 1/f over seven
    octaves from 0.1 mm), no dominant period and no dominant scale.

For each it prints the step response's slope (k = 2), its residual RMS, the steps resolved and
the repeatability, measured on the recipe's map (``--measure-on fused`` for the fused one).
Targets (issue 9): slope 1 ± 0.01 and residual RMS ≤ 2 µm on each print.

Run: ``.venv/bin/python benchmarks/sweep_textures.py [--prints NAME ...] [--measure-on MAP]
[--plane-fill]``
(about 3–6 min per print on a 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_settings  # noqa: E402

_CHESS = ('{ kind = "chessboard", cols = 14, rows = 14, square_mm = 4.0, margin_mm = 4.0, '
          'speckle = 0.22, speckle_mm = 0.2, texel_mm = %s }')
PRINTS = {
    "chessboard-0.015": _CHESS % "0.015",
    "chessboard-0.03": _CHESS % "0.03",
    "speckle": ('{ kind = "noise", albedo = 0.5, contrast = 0.25, scale_mm = 1.0, '
                'texel_mm = 0.015 }'),
    "natural": ('{ kind = "natural", albedo = 0.5, contrast = 0.3, finest_mm = 0.1, octaves = 7, '
                'texel_mm = 0.015 }'),
}


def variant(recipe_text: str, texture: str, measure_on: str | None,
            plane_fill: bool = False) -> str:
    """The recipe with the panel's texture replaced (its ``measure_on``, if given, and
    ``[ocfn] plane_fill = true`` with ``plane_fill``)."""
    if "[rig.camera.vary]" in recipe_text:
        raise SystemExit("the recipe already has [rig.camera.vary]: not supported here")
    text = recipe_text.replace("[rig.stage]", f'[rig.camera.vary]\n"panel.texture" = {texture}\n\n'
                               "[rig.stage]", 1)
    if measure_on:
        text = bench_settings.set_recipe_key(text, "measure_on", f'"{measure_on}"')
    if plane_fill:  # the bundled sweeps set it already; another recipe may not
        text = bench_settings.set_recipe_key(text, "plane_fill", "true", table="ocfn")
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", type=Path, default=ROOT / "recipes" / "resolution-30um.toml")
    ap.add_argument("--prints", nargs="*", choices=list(PRINTS), default=list(PRINTS))
    ap.add_argument("--measure-on", choices=("stereo", "fused"), default=None,
                    help="the map to measure on (default: the recipe's)")
    ap.add_argument("--plane-fill", action="store_true",
                    help="[ocfn] plane_fill = true: holes whose stereo rim is one plane take it")
    args = ap.parse_args(argv)
    from inspection.run_cli import run_recipe

    base = args.recipe.read_text()
    print("| print | slope (k=2) | residual RMS µm | resolved | repeatability µm | wall s |")
    print("| --- | --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.prints:
            recipe = Path(tmp) / f"{args.recipe.stem}-{name}.toml"
            recipe.write_text(variant(base, PRINTS[name], args.measure_on, args.plane_fill))
            out = Path(tmp) / name
            out.mkdir()
            start = time.perf_counter()
            run_recipe(recipe, out=out, report=False)
            wall = time.perf_counter() - start
            (run_dir,) = list(out.iterdir())
            response = json.loads((run_dir / "analysis.json").read_text())["step_response"]
            fit = response["fit"]
            rep = response["repeatability_um"]
            print(f"| {name} | {fit['slope']:.4f} ± {fit['slope_u']:.4f} | "
                  f"{fit['residual_rms_um']:.2f} | {response['resolved_count']}/"
                  f"{response['tested_count']} | {'n/a' if rep is None else f'{rep:.2f}'} | "
                  f"{wall:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
