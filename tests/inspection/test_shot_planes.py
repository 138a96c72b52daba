"""Single-shot planes: nothing is found where stereo is blind, and a found plane with nothing to
fit is listed as not measured instead of vanishing from ``analysis.json``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from inspection.analysis.regions import shot_regions
from inspection.analysis.run import analyse
from inspection.recipe import load_recipe

ROOT = Path(__file__).resolve().parents[2]
H, W, F = 240, 320, 800.0
P1 = np.array([[F, 0, W / 2, 0], [0, F, H / 2, 0], [0, 0, 1, 0]], dtype=np.float64)


def _board_with_a_blind_strip() -> np.ndarray:
    """A frontal board at 250 mm whose left 40 columns hold a prior's extrapolation 6 mm off."""
    depth = np.full((H, W), 250.0, np.float32)
    depth += np.random.default_rng(0).normal(0.0, 0.02, (H, W)).astype(np.float32)
    depth[:, :40] -= 6.0
    return depth


def test_no_plane_is_found_in_the_blind_columns():
    spec = load_recipe(ROOT / "recipes" / "textureless-paper.toml").protocol
    depth = _board_with_a_blind_strip()
    seen = shot_regions(depth, spec, P1=P1)
    assert len(seen) == 2 and seen[1]["mask"][:, :40].all()  # the strip as a plane of its own
    regions = shot_regions(depth, spec, P1=P1, blind_px=40)
    assert len(regions) == 1 and not regions[0]["mask"][:, :40].any()
    assert regions[0]["mask"][:, 48:].all()


def test_a_found_plane_with_nothing_to_fit_is_listed_as_not_measured():
    recipe = load_recipe(ROOT / "recipes" / "textureless-paper.toml")
    measured = {"region": "plane-0", "bbox_px": [0, 0, W, H], "depth_mm": 250.0,
                "frame_depths_mm": [250.0], "rms_um": 20.0, "ptv_um": 120.0, "n_px": 60000,
                "noise_um": 20.0, "n_eff": 600.0, "misfit_um": 0.0}
    empty = {"region": "plane-1", "bbox_px": [0, 0, 40, H], "n_px": 0,
             "mask": "regions/step0000_plane-1.png"}
    manifest = {"run_id": "20261218T000000Z_textureless-paper",
                "steps": [{"index": 0, "regions": [measured, empty]}]}
    planes = analyse(manifest, recipe)["planes"]
    assert [p["region"] for p in planes] == ["plane-0", "plane-1"]
    assert planes[0]["measured"] is True and planes[0]["budget"]["U"] is not None
    assert planes[1]["measured"] is False and planes[1]["depth_mm"] is None
    assert planes[1]["budget"] is None
    assert planes[1]["depth_text"].startswith("not measured (found on the fused depth")
    box = {"region": "label", "bbox_px": [0, 0, 40, H], "n_px": 0}  # a recipe's box: not found
    manifest["steps"][0]["regions"] = [measured, box]
    text = analyse(manifest, recipe)["planes"][1]["depth_text"]
    assert text == "not measured (no pixel of the measured depth map in the region to fit)"


def test_the_sheet_recipe_fills_planar_holes_and_measures_on_stereo():
    recipe = load_recipe(ROOT / "recipes" / "textureless-paper.toml")
    assert recipe.options.plane_fill is True
    assert recipe.protocol.measure_on == "stereo"


def test_a_plane_filled_map_may_be_measured_on_fused():
    from inspection.recipe import parse_recipe

    path = ROOT / "recipes" / "textureless-paper.toml"
    text = path.read_text(encoding="utf-8").replace('measure_on = "stereo"',
                                                    'measure_on = "fused"')
    recipe = parse_recipe(text, source=path)  # its statistics come from the measured pixels
    assert recipe.options.plane_fill is True and recipe.protocol.measure_on == "fused"
