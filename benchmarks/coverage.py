"""Coverage of the expanded uncertainties: does ±U (k = 2) hold the virtual rig's truth?

Runs short variants of the bundled recipes in-process (``inspection.run_cli.run_recipe``, the
runner and the analysis as ``ocfn run`` does them, without the PDF): card scenes with different
sensor-noise seeds and card layouts (one frame each), resolution sweeps with different panel
textures and step sizes (few positions, two frames per position), and the inclined sheet's
planes with different seeds and inclinations. For every result it compares the analysis's
value with the rig's ground truth: E_n = |measured − true| / U, and U / |error|.

Results: each card's depth (truth: the rendered card's plane fitted the same way), each step's
displacement and each sweep's slope (truth: the rendered travel), each single-shot plane's
depth (truth: the least-squares plane of the rendered surface over the very pixels the
measured plane used, on the measured plane's centre ray: the same measurand).
Planes the fused map found where stereo has no match (the prior alone), or with no pixel of
the measured map to fit, are not reported as measured (the analysis abstains: no stereo, no
measurement); they are counted apart and are misses in the "all" row (no answer = wrong); the
row "all, abstentions left out" stands beside.
The stage is declared to the budget by its specification; the rig renders at the stage's
reported position, so its truth holds no stage error: for slopes the table also gives E_n with
the camera's part of U alone (the stage components left out).

The sheet of the bundled scene lies 0.2 mm in front of its board, so a plane over both spans two
surfaces; two extra runs put the sheet flush with the board and are tabled apart.

    nice .venv/bin/python benchmarks/coverage.py [--quick] [--keep DIR] [--card-frames N]
        [--sheet-frames 3] [--only cards|sweep|sheet] [--measure-on stereo|fused]
        [--validation] [--json FILE]

Targets: fraction with |E_n| ≤ 1 ≥ 0.9 (0.95 the aim), median U/|error| ≤ 3.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_settings import set_recipe_key  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CARD_Z = (220.0, 230.0, 240.0, 250.0, 260.0, 270.0)
CARD_LABELS = ("8", "9", "10", "J", "Q", "K")



def card_recipe(seed: int, shift_mm: float, frames: int | None = None) -> str:
    """The bundled card recipe with another sensor seed and layout (``frames``: None keeps the
    recipe's own)."""
    text = (ROOT / "recipes" / "card-depth.toml").read_text(encoding="utf-8")
    text = set_recipe_key(text, "seed", str(seed))
    if frames is not None:
        text = set_recipe_key(text, "frames", str(frames))
    if shift_mm:
        vary = "\n".join(f'"card-{label}.center_mm" = {_card_centre(label, shift_mm)}'
                         for label in CARD_LABELS)
        text = text.replace("[ocfn]", f"[rig.camera.vary]\n{vary}\n\n[ocfn]", 1)
        for label, z in zip(CARD_LABELS, CARD_Z, strict=True):
            text = set_recipe_key(text, f'"{label}"', f"{z + shift_mm:.1f}")
    return text


def _card_centre(label: str, shift_mm: float) -> str:
    scene = (ROOT / "inspection" / "scenes" / "cards.toml").read_text(encoding="utf-8")
    block = scene.split(f'name = "card-{label}"', 1)[1]
    x, y, z = (float(v) for v in re.search(r"center_mm = \[([^\]]+)\]", block)[1].split(","))
    return f"[{x}, {y}, {z + shift_mm}]"


def sweep_recipe(texture_seed: int, step_um: float, count: int) -> str:
    text = (ROOT / "recipes" / "resolution-30um.toml").read_text(encoding="utf-8")
    text = set_recipe_key(text, "url", '"sim://?time_scale=1000"')
    text = set_recipe_key(text, "step_um", f"{step_um}")
    text = set_recipe_key(text, "count", str(count))
    text = set_recipe_key(text, "settle_s", "0.0")
    text = text.replace("[ocfn]", f"[rig.camera.vary]\nseed = {texture_seed}\n\n[ocfn]", 1)
    return text


def sheet_recipe(seed: int, angle_deg: float, flush: bool = False, frames: int = 1) -> str:
    text = (ROOT / "recipes" / "textureless-paper.toml").read_text(encoding="utf-8")
    text = set_recipe_key(text, "seed", str(seed))
    text = set_recipe_key(text, "frames", str(frames))
    vary = (f'"sheet.rotation_deg" = [0.0, {angle_deg}, 0.0]\n'
            f'"board.rotation_deg" = [0.0, {angle_deg}, 0.0]')
    if flush:  # the sheet 10 µm (not 200 µm) in front of the board: one surface, one truth
        vary += '\n"sheet.center_mm" = [2.0, 0.0, 239.99]'

    return text.replace("[ocfn]", f"[rig.camera.vary]\n{vary}\n\n[ocfn]", 1)


def run(text: str, name: str, work: Path) -> dict:
    """Run a recipe's text in-process; returns its analysis.json."""
    from inspection.run_cli import run_recipe

    path = work / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    out = work / "runs"
    with contextlib.redirect_stdout(io.StringIO()):
        run_recipe(path, out=out, report=False)
    folder = sorted(out.glob(f"*_{_recipe_name(text)}"))[-1]
    analysis = json.loads((folder / "analysis.json").read_text(encoding="utf-8"))
    folder.rename(out / name)
    return analysis


def _recipe_name(text: str) -> str:
    return re.search(r'(?m)^name\s*=\s*"([^"]+)"', text)[1]


def results(kind: str, label: str, analysis: dict) -> list[dict]:
    """(type, label, measured, truth, U, U without the stage) of every result with a truth."""
    rows = []
    if kind == "cards":
        for card in analysis.get("cards", []):  # found: a card with no U stated is a miss
            if card.get("truth_mm") is not None and card.get("measured_mm") is not None:
                rows.append({"type": "card depth", "run": label, "item": card["label"],
                             "error": card["measured_mm"] - card["truth_mm"],
                             "U": card.get("u_mm") or 0.0, "unit": "mm"})
            elif card.get("measured_mm") is None:  # not found: no answer, a miss
                rows.append({"type": "card depth", "run": label, "item": card["label"],
                             "error": float("nan"), "U": 0.0, "unit": "mm"})
    elif kind == "sweep":
        response = analysis["step_response"]
        steps = response["steps"]
        for s in steps[1:]:
            if s.get("truth_um") is not None and s.get("measured_um") is not None:
                rows.append({"type": "step displacement", "run": label, "item": s["index"],
                             "error": s["measured_um"] - s["truth_um"],
                             "U": s.get("u_um") or 0.0, "unit": "µm"})
        x = np.array([s["commanded_um"] for s in steps])
        t = np.array([s.get("truth_um", np.nan) for s in steps])
        b = response.get("slope_budget")
        if b and np.isfinite(t).all():
            true_slope = float(np.polyfit(x, t, 1)[0])
            camera = math.sqrt(sum(c["contribution"] ** 2 for c in b["components"]
                                   if c["contribution"] is not None
                                   and not c["name"].startswith("stage")))
            rows.append({"type": "sweep slope", "run": label, "item": "slope",
                         "error": b["value"] - true_slope, "U": b["U"],
                         "U_camera": b["k"] * camera, "unit": "1"})
    else:
        for plane in analysis.get("planes", []):
            budget = plane.get("budget")
            truth = plane.get("truth_at_centre_mm")
            if plane.get("depth_mm") is None:  # found, nothing on the measured map: a miss
                rows.append({"type": "plane depth, no stereo (abstained)", "run": label,
                             "item": plane["region"], "error": float("nan"), "U": 0.0,
                             "unit": "mm"})
                continue
            if truth is not None and budget:
                alone = any("without stereo support" in w for w in budget.get("warnings", []))
                kind = "plane depth, no stereo (abstained)" if alone else "plane depth"
                if "flush" in label and not alone:
                    kind = "plane depth, sheet flush with the board"
                rows.append({"type": kind, "run": label, "item": plane["region"],
                             "error": plane["depth_mm"] - truth,
                             "U": budget["U"] or 0.0, "unit": "mm"})
    return rows


def _en(row: dict, key: str = "U") -> float:
    return abs(row["error"]) / row[key] if row[key] else float("inf")


def table(rows: list[dict], key: str = "U") -> list[str]:
    out = ["| result | n | no U stated | fraction |E_n| ≤ 1 | median U/|error| (U stated) "
           "| median |error| | median U |", "|---|---:|---:|---:|---:|---:|---:|"]
    kinds = sorted({r["type"] for r in rows})
    answered = "all, abstentions left out"
    for kind in [*kinds, "all", answered]:
        sel = [r for r in rows if (kind in ("all", answered) or r["type"] == kind) and key in r
               and not (kind == answered and "abstained" in r["type"])]
        if not sel:
            continue
        en = np.array([_en(r, key) for r in sel])  # no U stated: a miss
        # over the results that state a U (an abstention's ratio would pull the median down)
        ratio = np.array([r[key] / max(abs(r["error"]), 1e-12) for r in sel if r[key]]
                         or [np.nan])
        unit = sel[0]["unit"] if kind not in ("all", answered) else ""
        err = np.nanmedian([abs(r["error"]) for r in sel])
        u = np.median([r[key] for r in sel if r[key]] or [np.nan])
        missing = sum(1 for r in sel if not r[key])
        out.append(f"| {kind} | {len(sel)} | {missing} | {np.mean(en <= 1.0):.2f} | "
                   f"{np.median(ratio):.2f} | "
                   + (f"{err:.3g} {unit} | {u:.3g} {unit} |" if unit else "- | - |"))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one run of each kind")
    parser.add_argument("--keep", type=Path, help="keep the run folders here")
    parser.add_argument("--json", type=Path, help="write every result here")
    parser.add_argument("--card-frames", type=int, default=None,
                        help="frames per card scene (default: the recipe's, 3; the budget's "
                             "repeatability needs >= 2, and with 1 it says U leaves it out)")
    parser.add_argument("--sheet-frames", type=int, default=1,
                        help="frames per inclined-sheet shot (the bundled recipe takes 1)")
    parser.add_argument("--only", choices=("cards", "sweep", "sheet"), help="one kind of run")
    parser.add_argument("--measure-on", choices=("stereo", "fused"), default=None,
                        help="the map every recipe measures on (default: each recipe's own)")
    parser.add_argument("--validation", action="store_true",
                        help="other seeds, textures, layouts and inclinations than the default "
                             "set (a check on runs the budgets were not looked at against)")
    args = parser.parse_args(argv)
    plan: list[tuple[str, str, str]] = []
    card_runs = [(s, d) for d in (0.0, 5.0, -5.0) for s in (1, 2, 3)]
    sweep_runs = [(t, st) for t in (212, 7, 99) for st in (30.0, 60.0)]
    sheet_runs = [(1, 35.0, False), (2, 35.0, False), (3, 25.0, False), (4, 45.0, False),
                  (5, 30.0, False), (6, 35.0, True), (7, 30.0, True)]
    if args.validation:
        card_runs = [(s, d) for d in (0.0, 3.0, -4.0) for s in (41, 42, 43)]
        sweep_runs = [(t, st) for t in (31, 57, 1234) for st in (30.0, 45.0)]
        sheet_runs = [(41, 28.0, False), (42, 33.0, False), (43, 40.0, False),
                      (44, 38.0, False), (45, 27.0, False), (46, 42.0, True), (47, 32.0, True)]
    if args.quick:
        card_runs, sweep_runs, sheet_runs = card_runs[:1], sweep_runs[:1], sheet_runs[:1]
    for seed, shift in card_runs:
        plan.append(("cards", f"cards-seed{seed}-shift{shift:+.0f}mm",
                     card_recipe(seed, shift, args.card_frames)))
    for texture, step in sweep_runs:
        plan.append(("sweep", f"sweep-tex{texture}-{step:.0f}um",
                     sweep_recipe(texture, step, count=4)))
    for seed, angle, flush in sheet_runs:
        plan.append(("sheet", f"sheet{'-flush' if flush else ''}-seed{seed}-{angle:.0f}deg",
                     sheet_recipe(seed, angle, flush, args.sheet_frames)))
    if args.only:
        plan = [p for p in plan if p[0] == args.only]
    if args.measure_on:
        plan = [(kind, label, set_recipe_key(text, "measure_on", f'"{args.measure_on}"'))
                for kind, label, text in plan]
    rows: list[dict] = []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="coverage-") as scratch:
        work = args.keep or Path(scratch)
        work.mkdir(parents=True, exist_ok=True)
        for number, (kind, label, text) in enumerate(plan, start=1):
            t0 = time.perf_counter()
            analysis = run(text, label, work)
            new = results(kind, label, analysis)
            rows += new
            worst = max((_en(r) for r in new), default=float("nan"))
            print(f"[{number}/{len(plan)}] {label}: {len(new)} results, worst |E_n| "
                  f"{worst:.2f}, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    card_frames = args.card_frames or "the recipe's " + re.search(
        r"(?m)^frames\s*=\s*(\d+)", (ROOT / "recipes" / "card-depth.toml").read_text())[1]
    print(f"{len(plan)} virtual-rig runs ({card_frames} frame(s) per card scene, "
          f"{args.sheet_frames} per sheet shot), "
          f"{len(rows)} results, "
          f"{time.perf_counter() - started:.0f} s\n")
    print("\n".join(table(rows)))
    slopes = [r for r in rows if "U_camera" in r]
    if slopes:
        print("\nsweep slopes with the camera's part of U only (the rig's truth holds no stage "
              "error):\n")
        print("\n".join(table(slopes, key="U_camera")))
    print("\n| run | result | error | U | E_n |\n|---|---|---:|---:|---:|")
    for r in rows:
        print(f"| {r['run']} | {r['type']} {r['item']} | {r['error']:+.3g} {r['unit']} | "
              f"{r['U']:.2g} {r['unit']} | {_en(r):.2f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
