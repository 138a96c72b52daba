"""Budget components with known answers: the edge pixels' pull, the truth over the used pixels,
and the abstention where the fused depth rests on the prior alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from inspection.analysis import budget as gum
from inspection.analysis import judge
from inspection.analysis.regions import EDGE_ERODE_PX, fit_regions, used_pixels

H, W, F = 200, 240, 800.0
P1 = np.array([[F, 0, W / 2, 0], [0, F, H / 2, 0], [0, 0, 1, 0]], dtype=np.float64)


def _card(band_mm: float, noise_mm: float = 0.002, seed: int = 3):
    """A frontal card at 250 mm whose outline band (within the matching reach) reads nearer."""
    import cv2

    rng = np.random.default_rng(seed)
    mask = np.zeros((H, W), dtype=bool)
    mask[40:160, 50:190] = True
    size = 2 * EDGE_ERODE_PX + 1
    inner = cv2.erode(mask.astype(np.uint8),
                      cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))).astype(bool)
    depth = np.full((H, W), 250.0) + rng.normal(0.0, noise_mm, (H, W))
    depth[mask & ~inner] += band_mm
    return depth.astype(np.float32), mask, inner


def test_edge_band_pull_is_measured_and_enters_the_budget():
    depth, mask, inner = _card(band_mm=-0.5)
    truth = np.full((H, W), 250.0, dtype=np.float32)
    row = fit_regions([depth], [{"name": "card-J", "mask": mask}], P1=P1, robust=False,
                      truth_depth=truth)[0]
    band_share = 1.0 - inner.sum() / mask.sum()
    error_um = (row["depth_mm"] - 250.0) * 1000.0
    # a least-squares plane is pulled by the band's share of its bias: band_share · (−500 µm)
    assert error_um == pytest.approx(-500.0 * band_share, rel=0.05)
    # leaving the band out (tilt kept) moves the depth back by as much
    assert row["edge_sensitivity_um"] == pytest.approx(-error_um, rel=0.05)
    assert row["edge_kept"] == pytest.approx(1.0 - band_share, abs=0.01)
    b = judge.depth_budget({**row, "frame_depths_mm": [row["depth_mm"]]},
                           gum.calibration_uncertainty(None))
    edge = next(c for c in b["components"] if c["name"].startswith("edge pixels"))
    assert edge["u"] == pytest.approx(abs(error_um) / 1000.0 / math.sqrt(3.0), rel=0.1)
    assert b["U"] >= abs(error_um) / 1000.0  # the pull is inside ±U


def test_edge_component_is_nil_without_a_biased_band():
    depth, mask, _ = _card(band_mm=0.0, noise_mm=0.05)
    row = fit_regions([depth], [{"name": "plane-0", "mask": mask}], P1=P1, robust=False)[0]
    b = judge.depth_budget(row, gum.calibration_uncertainty(None))
    edge = next(c for c in b["components"] if c["name"].startswith("edge pixels"))
    noise = next(c for c in b["components"] if c["name"].startswith("per-pixel noise"))
    # white noise: Δ is within its expected spread, the excess is (nearly) nothing
    assert edge["u"] < 0.5 * noise["u"]


def test_truth_of_a_found_plane_is_taken_over_the_pixels_it_used():
    depth = np.full((H, W), np.nan, dtype=np.float32)
    depth[60:140, 60:120] = 240.0  # measured only on the left part of the region
    truth = np.full((H, W), 240.0, dtype=np.float32)
    truth[:, 120:] = 239.8  # a second surface, 0.2 mm nearer, where nothing was measured
    mask = np.zeros((H, W), dtype=bool)
    mask[60:140, 60:180] = True
    row = fit_regions([depth], [{"name": "plane-0", "mask": mask}], P1=P1, robust=False,
                      truth_depth=truth)[0]
    assert row["truth_at_centre_mm"] == pytest.approx(240.0, abs=1e-4)
    from inspection.analysis.fitting import trimmed_plane_fit

    fit = trimmed_plane_fit(depth, mask, P1=P1, robust=False, trim_sigma=0.0)
    used = used_pixels(fit, mask, (H, W))
    assert used.sum() == 80 * 60 and used[60:140, 60:120].all()


def test_prior_alone_is_an_abstention_not_a_measurement():
    cal = gum.calibration_uncertainty(None)
    region = {"depth_mm": 248.16, "noise_um": 60.0, "n_eff": 30.0, "misfit_um": 0.0,
              "frame_depths_mm": [248.16], "stereo_depth_mm": None, "stereo_share": 0.0,
              "label": "8", "nominal_mm": 250.0}
    entry = judge.plane_entry(region, cal)
    assert entry["measured"] is False and entry["budget"]["U"] is None
    assert entry["depth_text"] == "not measured (no stereo support; the prior alone reads " \
                                  "248.2 mm)"
    tiny = judge.depth_budget({**region, "stereo_share": 0.5, "stereo_depth_mm": 248.1,
                               "noise_um": None, "n_eff": None, "n_px": 7}, cal)
    assert not tiny["measured"] and tiny["U"] is None
    assert tiny["text"].startswith("not measured (7 px, too few to evaluate the noise")
    cards = [{"label": "8", "nominal_mm": 250.0, "measured_mm": 248.16, "error_mm": -1.84,
              "error_pct": -0.736, "tolerance_pct": 1.0}]
    judge.judge_cards(cards, [region], cal, rule="guarded")
    assert cards[0]["status"] == gum.NOT_MEASURABLE


def _smooth(rng, sigma_px: float, shape=(160, 200)) -> np.ndarray:
    from scipy.ndimage import gaussian_filter

    field = gaussian_filter(rng.standard_normal(shape), sigma_px)
    return field / field.std()


def test_the_pattern_the_same_on_every_frame_is_told_from_the_new_noise():
    from types import SimpleNamespace

    from inspection.analysis.budget import region_noise
    from inspection.analysis.regions import noise_summary

    rng = np.random.default_rng(11)
    fixed = 40.0 * _smooth(rng, 2.0)  # µm: the texture's pattern, the same on every frame
    frames = [fixed + 60.0 * rng.standard_normal(fixed.shape) for _ in range(4)]
    summary = noise_summary([SimpleNamespace(residual_um=f) for f in frames])
    alone = region_noise(fixed)
    expected = alone["noise_um"] / math.sqrt(alone["n_eff"])
    assert summary["u_pattern_um"] == pytest.approx(expected, rel=0.25)
    assert summary["u_single_um"] > summary["u_pattern_um"]
    # new noise on every frame and no pattern: (nearly) nothing is the same on every frame
    white = [60.0 * rng.standard_normal(fixed.shape) for _ in range(4)]
    none = noise_summary([SimpleNamespace(residual_um=f) for f in white])
    assert none["u_pattern_um"] < 0.3 * none["u_single_um"]
    # one frame: nothing to tell apart
    assert "u_pattern_um" not in noise_summary([SimpleNamespace(residual_um=frames[0])])


def test_a_fused_map_is_judged_on_its_measured_pixels():
    """Half the card is measured (noise 50 µm), half filled exactly on the plane (a rim fill):
    the fused fit's noise, RMS and pixel count are the measured pixels', and its trim keeps them,
    where counting the filled pixels as measurements would drop the stereo and the noise."""
    rng = np.random.default_rng(5)
    mask = np.zeros((H, W), dtype=bool)
    mask[40:160, 50:190] = True
    plane = np.full((H, W), 250.0, dtype=np.float32)
    stereo = (plane + rng.normal(0.0, 0.05, (H, W))).astype(np.float32)
    stereo[rng.random((H, W)) < 0.5] = np.nan
    fused = np.where(np.isfinite(stereo), stereo, plane).astype(np.float32)
    region = [{"name": "card-J", "mask": mask}]
    row = fit_regions([fused], region, P1=P1, robust=True, trim_sigma=2.0,
                      reference_maps=[stereo])[0]
    alone = fit_regions([stereo], region, P1=P1, robust=True, trim_sigma=2.0)[0]
    naive = fit_regions([fused], region, P1=P1, robust=True, trim_sigma=2.0)[0]
    measured = int(np.isfinite(stereo[mask]).sum())
    # the trim keeps as many measured pixels as on the stereo alone (most of them)
    assert row["n_px"] == pytest.approx(alone["n_px"], rel=0.01)
    assert row["n_px"] > 0.9 * measured
    assert row["noise_um"] == pytest.approx(alone["noise_um"], rel=0.02)
    assert row["rms_um"] == pytest.approx(alone["rms_um"], rel=0.02)
    assert row["stereo_share"] == pytest.approx(measured / mask.sum())
    assert abs(row["depth_mm"] - 250.0) < 0.002
    # the filled pixels counted as measurements: the trim keeps them alone, the noise vanishes
    assert naive["noise_um"] < 0.01 * alone["noise_um"]
