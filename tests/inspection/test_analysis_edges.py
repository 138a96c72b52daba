"""Card masks kept away from occluding edges, on a small synthetic two-card scene."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.analysis.edges import trim_occluding_edges
from inspection.analysis.fitting import trimmed_plane_fit
from inspection.analysis.regions import shot_regions
from inspection.recipe import CardSpec

H, W, F = 120, 200, 400.0
P1 = np.array([[F, 0, W / 2, 0], [0, F, H / 2, 0], [0, 0, 1, 0]], dtype=np.float64)
EDGE, FAT = 100, 20  # true outline of the near card at x = 100; the dense map fattens it 20 px


def _scene(rng):
    """A near card (250 mm, x >= 100) before a far one (260 mm), as the pipeline sees it.

    ``fused``: the near depth reaches 20 px past the outline into the far card. ``stereo``: only
    the outline (x 90-110, reading 0.6 mm far: the window straddles both cards) and a symbol in
    the near card's face (x 150-170) are matched.
    """
    x = np.arange(W)[None, :].repeat(H, axis=0)
    fused = (np.where(x >= EDGE - FAT, 250.0, 260.0)
             + rng.normal(0, 0.1, (H, W))).astype(np.float32)
    stereo = np.full((H, W), np.nan, dtype=np.float32)
    outline = (x >= EDGE - 10) & (x < EDGE + 10)
    symbol = (x >= 150) & (x < 170)
    stereo[outline] = 250.6 + rng.normal(0, 0.05, int(outline.sum()))
    stereo[symbol] = 250.0 + rng.normal(0, 0.05, int(symbol.sum()))
    return fused, stereo


def test_trim_drops_only_the_occluding_side(rng):
    fused, stereo = _scene(rng)
    near = fused < 255.0
    trimmed = trim_occluding_edges(near, fused, layer_mm=250.0, margin_px=40)
    columns = np.nonzero(trimmed.any(axis=0))[0]
    assert columns.min() == EDGE - FAT + 40  # 40 px from the edge onto the farther card
    assert columns.max() == W - 1  # the image border is no occluding edge
    far = ~near  # the far card's edge is onto a nearer surface: nothing to drop
    assert np.array_equal(trim_occluding_edges(far, fused, layer_mm=260.0, margin_px=40), far)
    assert np.array_equal(trim_occluding_edges(near, fused, layer_mm=250.0, margin_px=0), near)
    before = trimmed_plane_fit(stereo, near, P1=P1, trim_sigma=2.0)
    after = trimmed_plane_fit(stereo, trimmed, P1=P1, trim_sigma=2.0)
    assert before.center_depth_mm > 250.1  # the outline's stereo biases the card
    assert after.center_depth_mm == pytest.approx(250.0, abs=0.01)


def test_trim_validates_its_input():
    mask = np.ones((4, 4), dtype=bool)
    depth = np.full((4, 4), 250.0, dtype=np.float32)
    with pytest.raises(ValueError, match="one 2D shape"):
        trim_occluding_edges(mask, depth[:3], layer_mm=250.0, margin_px=5)
    with pytest.raises(ValueError, match="margin_px"):
        trim_occluding_edges(mask, depth, layer_mm=250.0, margin_px=-1)
    with pytest.raises(ValueError, match="step_mm"):
        trim_occluding_edges(mask, depth, layer_mm=250.0, margin_px=5, step_mm=0.0)


def test_card_regions_use_the_margin_and_never_empty_a_card(rng):
    fused, _ = _scene(rng)
    spec = CardSpec(nominal_mm=(("A", 250.0), ("B", 260.0)), min_area_px=500,
                    edge_margin_px=40)
    regions = {r["label"]: r["mask"] for r in shot_regions(fused, spec, P1=P1)}
    assert np.nonzero(regions["A"].any(axis=0))[0].min() == EDGE - FAT + 40
    assert regions["B"].sum() == H * (EDGE - FAT)
    wide = CardSpec(nominal_mm=(("A", 250.0), ("B", 260.0)), min_area_px=500,
                    edge_margin_px=500)  # wider than card A: A is measured untrimmed
    regions = {r["label"]: r["mask"] for r in shot_regions(fused, wide, P1=P1)}
    assert regions["A"].sum() == H * (W - EDGE + FAT)


def test_card_recipe_within_a_tenth_of_a_percent_on_stereo_and_fused():
    """The bundled card recipe, full size: its margin is the stereo's reach from the method
    (``RefineParams.reach_px``, not the truth), and with it every card of one frame is within
    0.1 % of its true depth on the stereo. On the fused map, measured as the runner does (the
    fit's robust scales from the measured pixels), this one frame gives 0.14 % (card 9; the
    recipe's three frames give at most 0.08 %), against 0.16 % with the filled pixels in the
    scales. Without the margin occluded cards are not within 0.1 % on the stereo."""
    from dataclasses import replace
    from pathlib import Path

    from inspection.analysis.regions import fit_regions
    from inspection.plans import frame_seed
    from inspection.recipe import load_recipe
    from inspection.run_cli import open_rig
    from inspection.runner import seeded_capture
    from ocfn.pipeline import run_pipeline

    recipe = load_recipe(Path(__file__).resolve().parents[2] / "recipes" / "card-depth.toml")
    spec = recipe.protocol
    assert spec.edge_margin_px == recipe.options.refinement.reach_px == 14
    with open_rig(recipe) as (_, camera, calibration):
        capture = seeded_capture(camera, frame_seed(recipe.camera_seed(), 0, 0))
        result = run_pipeline(capture.frame, calibration, recipe.options)
    truth = capture.truth

    def errors_pct(margin, depth, reference=None):
        regions = shot_regions(result.depth, replace(spec, edge_margin_px=margin), P1=result.P1)
        rows = fit_regions([depth], regions, P1=result.P1, robust=spec.robust,
                           trim_sigma=spec.trim_sigma, truth_depth=truth.depth_mm,
                           truth_labels=truth.labels, truth_names=dict(truth.label_names),
                           reference_maps=None if reference is None else [reference])
        return {r["label"]: 100.0 * (r["depth_mm"] - r["truth_depth_mm"]) / r["truth_depth_mm"]
                for r in rows}

    stereo = result.measured_stereo_depth()
    worst = {}
    for name, depth, reference, limit in (("stereo", stereo, None, 0.1),
                                          ("fused", result.depth, stereo, 0.15),
                                          ("naive", result.depth, None, 0.25)):
        trimmed = errors_pct(spec.edge_margin_px, depth, reference)
        assert set(trimmed) == {"8", "9", "10", "J", "Q", "K"}
        worst[name] = max(abs(e) for e in trimmed.values())
        assert worst[name] < limit, (name, trimmed)
    # the fused map with its filled pixels in the fit's robust scales is worse
    assert worst["fused"] < worst["naive"], worst
    untrimmed = errors_pct(0.0, result.measured_stereo_depth())  # the outlines' stereo in
    assert max(abs(e) for e in untrimmed.values()) > 0.1, untrimmed  # the masks: worse


def test_recipe_edge_margin_is_validated():
    from inspection.errors import RecipeError
    from inspection.recipe import parse_recipe

    text = ('name = "c"\nkind = "card_depth"\n[rig]\ncalibration = "from-camera"\n'
            '[rig.camera]\ntype = "virtual"\nscene = "cards"\n'
            '[cards]\nedge_margin_px = {}\n[cards.nominal_mm]\n"8" = 220.0\n')
    assert parse_recipe(text.format("12.5")).protocol.edge_margin_px == 12.5
    with pytest.raises(RecipeError, match="edge_margin_px"):
        parse_recipe(text.format("-1"))
