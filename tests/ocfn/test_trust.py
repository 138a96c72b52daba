"""No invented depth: thin support, a scene outside the search, a prior that does not fit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ocfn.fusion import fuse
from ocfn.pipeline import PipelineOptions, run_pipeline_rectified
from ocfn.stereo import DisparityRange
from ocfn.trust import MIN_SUPPORT_FRACTION, assess, edge_fraction, fit_quality
from tests.helpers.stereo_scene import calibration

FAST = PipelineOptions(refine=False)


def _no_range():
    return replace(calibration(), metadata={})


def test_a_scene_with_texture_everywhere_is_metric(scene):
    left, right, _ = scene
    result = run_pipeline_rectified(left, right, _no_range(), FAST)
    assert result.depth_is_metric, result.warnings
    assert result.checks == {"support": True, "search_ends": True, "scale_sign": True,
                             "fit": True}  # auto: no given range to check the scene against
    assert result.fit["r2"] > 0.8 and result.fit["residual_rms_mm"] > 0
    summary = result.summary()
    assert summary["fit"]["r2"] == result.fit["r2"] and summary["warnings"] == []


def test_thin_support_is_not_metric(scene):
    left, right, _ = scene
    # texture only in a 12x12 px patch (0.5 % of the view); the rest is a plain grey wall
    thin_l = np.full_like(left, 1500)
    thin_r = np.full_like(right, 1500)
    thin_l[60:72, 100:112] = left[60:72, 100:112]
    thin_r[60:72, 100 - 40:112 - 40] = left[60:72, 100:112]
    result = run_pipeline_rectified(thin_l, thin_r, calibration(), FAST)
    assert 0 < result.valid_fraction < MIN_SUPPORT_FRACTION
    assert not result.depth_is_metric and result.checks["support"] is False
    (warning,) = [w for w in result.warnings if "thin stereo support" in w]
    assert f"{100 * result.valid_fraction:.2f} % of the view" in warning
    assert result.summary()["depth_is_metric"] is False


def test_a_scene_beyond_the_search_is_not_metric(scene):
    left, right, _ = scene
    # the scene lies at 240-300 mm (32-40 px); search 600-1000 mm (9.6-16 px) instead
    result = run_pipeline_rectified(left, right, calibration(),
                                    replace(FAST, depth_range_mm=(600.0, 1000.0)))
    assert not result.depth_is_metric
    assert result.checks["search_ends"] is False or result.checks["support"] is False
    assert any("ends of the disparity search" in w for w in result.warnings)
    # the same pair without a range: the coarse pass finds the scene and the result is metric
    auto = run_pipeline_rectified(left, right, _no_range(), FAST)
    assert auto.depth_is_metric and auto.depth_range["source"] == "auto"
    low, high = auto.depth_range["disparity_band_px"]
    assert low <= 32.0 and high >= 40.0


def test_wrong_sign_and_poor_fits_are_not_metric(scene):
    left, right, truth = scene
    stereo = truth.copy()
    stereo[::3] = np.nan
    search = DisparityRange(16, 48)
    edge = (0.0, 1000)
    common = dict(valid_fraction=0.6, n_points=int(np.isfinite(stereo).sum()), edge=edge,
                  search=search, median_depth_mm=270.0)
    inverted = fuse(-truth, stereo, mode="paper")  # a prior that runs the wrong way
    fit = {**inverted.fit.to_dict(), **fit_quality(stereo, inverted.scaled)}
    assert fit["a"] < 0
    checked = assess(fit=fit, kind="depth", **common)
    assert not checked.metric and checked.checks["scale_sign"] is False
    assert f"a = {fit['a']:.4g}" in checked.warnings[0]
    # an inverse-depth prior fitted in depth space must have a < 0: no warning
    assert assess(fit=fit, kind="inverse_depth", **common).checks["scale_sign"] is True
    noise = np.random.default_rng(3).random(truth.shape).astype(np.float32)
    poor = fuse(noise, stereo, mode="paper")
    fit = {**poor.fit.to_dict(), **fit_quality(stereo, poor.scaled)}
    checked = assess(fit={**fit, "a": abs(fit["a"])}, kind="depth", **common)
    assert checked.checks["fit"] is False and fit["r2"] < 0.5
    assert f"R² = {fit['r2']:.3f}" in checked.warnings[-1]


def test_a_flat_scene_with_a_low_r2_but_noise_level_residual_passes():
    rng = np.random.default_rng(0)
    stereo = (250.0 + 0.05 * rng.standard_normal((40, 50))).astype(np.float32)
    prior = np.full_like(stereo, 1.0) + 0.01 * rng.random((40, 50)).astype(np.float32)
    fused = fuse(prior, stereo, mode="paper")
    fit = {**fused.fit.to_dict(), **fit_quality(stereo, fused.scaled)}
    assert fit["r2"] < 0.5
    checked = assess(valid_fraction=1.0, n_points=stereo.size, edge=(0.0, stereo.size),
                     search=DisparityRange(0, 16), fit={**fit, "a": abs(fit["a"]) or 1.0},
                     kind="depth", median_depth_mm=250.0)
    assert checked.checks["fit"] is True


def test_edge_fraction_counts_matches_at_both_ends():
    search = DisparityRange(10, 32)  # 10..41
    disparity = np.array([[10.0, 10.5, 25.0, 41.0, np.nan, 30.0]], np.float32)
    fraction, count = edge_fraction(disparity, search)
    assert count == 5 and fraction == pytest.approx(3 / 5)
    assert edge_fraction(np.full((2, 2), np.nan, np.float32), search) == (0.0, 0)
