"""Trimmed plane fits, block medians and depth layers on small synthetic depth maps."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.analysis.fitting import (
    block_median,
    find_layers,
    scaled_projection,
    trimmed_plane_fit,
)

H, W, F = 120, 160, 400.0
P1 = np.array([[F, 0, W / 2, 0], [0, F, H / 2, 0], [0, 0, 1, 0]], dtype=np.float64)


def test_trimmed_fit_ignores_one_sided_mismatches(rng):
    from ocfn.measure import fit_plane

    depth = (250.0 + rng.normal(0, 0.05, (H, W))).astype(np.float32)
    bad = rng.random((H, W)) < 0.3
    depth[bad] += rng.uniform(3.0, 30.0, bad.sum()).astype(np.float32)  # always too far
    plain = fit_plane(depth, (0, 0, W, H), P1=P1)
    huber = fit_plane(depth, (0, 0, W, H), P1=P1, robust=True)
    trimmed = trimmed_plane_fit(depth, (0, 0, W, H), P1=P1, trim_sigma=3.0)
    assert plain.center_depth_mm > 253.0 and huber.center_depth_mm > 250.05
    assert trimmed.center_depth_mm == pytest.approx(250.0, abs=0.005)
    assert trimmed.n_px < 0.75 * H * W
    off = trimmed_plane_fit(depth, (0, 0, W, H), P1=P1, trim_sigma=0.0, robust=False)
    assert off.center_depth_mm == pytest.approx(plain.center_depth_mm)
    with pytest.raises(ValueError, match="trim_sigma"):
        trimmed_plane_fit(depth, (0, 0, W, H), P1=P1, trim_sigma=-1.0)


def test_block_median_and_scaled_projection():
    depth = np.arange(16, dtype=np.float32).reshape(4, 4)
    depth[0, 0] = np.nan
    small = block_median(depth, 2)
    assert small.shape == (2, 2) and small.dtype == np.float32
    assert small[0, 0] == pytest.approx(np.median([1, 4, 5]))
    assert np.array_equal(block_median(depth, 1), depth, equal_nan=True)
    P = scaled_projection(P1, 4)
    assert P[0, 0] == F / 4 and P[0, 2] == pytest.approx((W / 2 + 0.5) / 4 - 0.5)


def test_find_layers_separates_frontal_objects(rng):
    depth = np.full((H, W), 320.0, np.float32)
    depth[10:70, 10:90] = 220.0
    depth[50:110, 70:150] = 230.0
    depth += rng.normal(0, 0.3, (H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.05] = np.nan
    layers = find_layers(depth, min_area_px=500)
    centres = sorted(round(layer["depth_mm"]) for layer in layers)
    assert centres == [220, 230, 320]
    near = next(layer for layer in layers if abs(layer["depth_mm"] - 220) < 1)
    x, y, w, h = near["bbox"]
    assert (x, y) == (10, 10) and w == 80 and h == 60
    assert find_layers(np.full((8, 8), np.nan, np.float32)) == []


def test_a_crop_gives_the_same_plane(rng):
    from inspection.analysis.fitting import crop_to_region
    from ocfn.measure import fit_plane

    v, u = np.mgrid[0:H, 0:W]
    depth = (240.0 + 0.02 * (u - W / 2) + 0.01 * v + rng.normal(0, 0.01, (H, W)))
    depth = depth.astype(np.float32)
    box = (30, 20, 50, 40)
    full = fit_plane(depth, box, P1=P1)
    crop, inner, shifted = crop_to_region(depth, box, P1)
    part = fit_plane(crop, inner, P1=shifted)
    assert crop.shape == (40, 50) and inner == (0, 0, 50, 40)
    assert part.center_depth_mm == pytest.approx(full.center_depth_mm, abs=1e-9)
    assert part.tilt_x_deg == pytest.approx(full.tilt_x_deg, abs=1e-9)
    mask = np.zeros((H, W), bool)
    mask[50:90, 100:130] = True
    mask[60, 100] = False
    crop, inner, shifted = crop_to_region(depth, mask, P1)
    assert inner.shape == (40, 30) and not inner[10, 0]
    assert fit_plane(crop, inner, P1=shifted).center_depth_mm == pytest.approx(
        fit_plane(depth, mask, P1=P1).center_depth_mm, abs=1e-9)
