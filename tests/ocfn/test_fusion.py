"""Tests of the certainty-aware fusion (paper eq. 3–8) and its alignment modes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import griddata

from ocfn.errors import FrameError, NoStereoMatchesError
from ocfn.fusion import GAUSSIAN_SIGMA, fit_scale, fuse
from ocfn.interpolate import fill_holes


def _scene(rng, height=48, width=64):
    """A tilted plane with a raised box, a noisy stereo view of it with holes, a relative prior."""
    yy, xx = np.mgrid[0:height, 0:width]
    truth = 240.0 + 0.08 * xx + 0.05 * yy
    truth[12:30, 20:40] -= 6.0
    stereo = truth + rng.normal(0.0, 0.2, truth.shape)
    stereo[rng.random(truth.shape) < 0.25] = np.nan
    stereo[30:40, 45:60] = np.nan  # a textureless patch
    relative = 0.5 * truth - 100.0 + rng.normal(0.0, 0.3, truth.shape)
    return truth.astype(np.float32), stereo.astype(np.float32), relative.astype(np.float32)


def _literal_fusion(relative, stereo, interp):
    """Eq. 3–8 written out term by term, in float64, with an explicit 9×9 Gaussian."""
    valid = np.isfinite(stereo)
    x = relative[valid].astype(np.float64)
    y = stereo[valid].astype(np.float64)
    a = np.sum((x - x.mean()) * (y - y.mean())) / np.sum((x - x.mean()) ** 2)  # eq. 3
    b = y.mean() - a * x.mean()  # eq. 4
    scaled = a * relative.astype(np.float64) + b  # eq. 5
    certainty = np.ones_like(scaled)
    certainty[valid] = 1.0 / (1.0 + np.abs(stereo[valid] - scaled[valid]))  # eq. 6
    offsets = np.arange(-4, 5)
    kernel_1d = np.exp(-(offsets**2) / (2.0 * GAUSSIAN_SIGMA**2))
    kernel = np.outer(kernel_1d, kernel_1d) / kernel_1d.sum() ** 2
    padded = np.pad(certainty, 4, mode="reflect")  # numpy's reflect is OpenCV's reflect-101
    weight = np.zeros_like(certainty)
    height, width = certainty.shape
    for i, dy in enumerate(offsets):
        for j, dx in enumerate(offsets):
            weight += kernel[i, j] * padded[4 + dy : 4 + dy + height, 4 + dx : 4 + dx + width]
    fused = weight * scaled + (1.0 - weight) * interp  # eq. 8
    return a, b, scaled, weight, fused


def test_paper_mode_equals_a_literal_evaluation_of_eq_3_to_8(rng):
    _, stereo, relative = _scene(rng)
    result = fuse(relative, stereo, mode="paper", kind="depth")
    a, b, scaled, weight, fused = _literal_fusion(relative, stereo, fill_holes(stereo))
    assert result.fit.a == pytest.approx(a, rel=1e-6)  # float32 data, float64 sums
    assert result.fit.b == pytest.approx(b, rel=1e-6)
    assert result.fit.n == int(np.isfinite(stereo).sum())
    for array in (result.depth, result.scaled, result.weight, result.certainty):
        assert array.dtype == np.float32
    np.testing.assert_allclose(result.scaled, scaled, atol=2e-4)
    np.testing.assert_allclose(result.weight, weight, atol=1e-5)
    np.testing.assert_allclose(result.depth, fused, atol=5e-4)  # mm
    assert set(result.timings_s) == {"fit", "confidence", "smoothing", "interpolation", "blend"}


def test_paper_mode_agrees_with_griddata_interpolation(rng):
    _, stereo, relative = _scene(rng)
    valid = np.isfinite(stereo)
    interp = stereo.astype(np.float64).copy()
    interp[~valid] = griddata(
        np.argwhere(valid), stereo[valid], np.argwhere(~valid), method="linear"
    )
    outside = np.isnan(interp)  # outside the convex hull: nearest value, as the paper's Interp
    interp[outside] = griddata(
        np.argwhere(valid), stereo[valid], np.argwhere(outside), method="nearest"
    )
    *_, fused = _literal_fusion(relative, stereo, interp)
    difference = fuse(relative, stereo, mode="paper").depth - fused
    assert np.abs(difference).max() < 0.5  # mm
    assert np.sqrt(np.mean(difference**2)) < 0.05


def test_weight_is_exactly_one_far_from_stereo_so_the_prior_is_used_there():
    stereo = np.full((40, 40), np.nan, dtype=np.float32)
    stereo[:5, :5] = 250.0
    relative = np.full((40, 40), 1.0, dtype=np.float32)
    relative[:5, :5] = 2.0
    result = fuse(relative, stereo, mode="paper")
    assert (result.weight[15:, 15:] == 1.0).all()
    np.testing.assert_array_equal(result.depth[15:, 15:], result.scaled[15:, 15:])
    assert 0.0 <= result.weight.min() and result.weight.max() <= 1.0
    assert result.interp_fraction < 0.1


def test_inverse_mode_recovers_depth_from_an_affine_inverse_prior(rng):
    truth, stereo, _ = _scene(rng)
    prior = (3000.0 / truth + 0.5).astype(np.float32)  # affine in 1/Z, like Depth Anything
    exact = np.where(np.isfinite(stereo), truth, np.nan).astype(np.float32)
    result = fuse(prior, exact, mode="inverse", kind="inverse_depth")
    assert result.fit.space == "inverse"
    np.testing.assert_allclose(result.scaled, truth, rtol=1e-5)
    paper = fuse(prior, exact, mode="paper", kind="inverse_depth")
    assert paper.fit.a < 0  # depth fitted linearly to inverse depth: a negative scale
    assert np.abs(paper.scaled - truth).max() > 10 * np.abs(result.scaled - truth).max()


def test_inverse_mode_converts_a_depth_like_prior():
    relative = np.linspace(200.0, 300.0, 400, dtype=np.float32).reshape(20, 20)
    result = fuse(relative, relative.copy(), mode="inverse", kind="depth")
    np.testing.assert_allclose(result.depth, relative, rtol=1e-5)


def test_robust_mode_ignores_gross_stereo_mismatches(rng):
    relative = rng.uniform(1.0, 2.0, (60, 60)).astype(np.float32)
    stereo = (40.0 * relative + 180.0).astype(np.float32)
    outliers = rng.random(stereo.shape) < 0.15
    stereo[outliers] += rng.uniform(20.0, 60.0, outliers.sum()).astype(np.float32)
    robust = fit_scale(relative, stereo, robust=True)
    plain = fit_scale(relative, stereo)
    assert robust.a == pytest.approx(40.0, abs=0.2)
    assert robust.b == pytest.approx(180.0, abs=0.3)
    assert abs(plain.b - 180.0) > 3.0


def test_a_constant_prior_is_scaled_to_the_mean_and_warned():
    stereo = np.array([[200.0, 210.0], [np.nan, 220.0]], dtype=np.float32)
    result = fuse(np.ones((2, 2), np.float32), stereo, mode="paper")
    assert result.fit.a == 0.0 and result.fit.b == pytest.approx(210.0)
    assert any("constant" in w for w in result.warnings)


def test_bad_input_is_refused():
    good = np.ones((4, 4), dtype=np.float32)
    with pytest.raises(ValueError, match="fusion mode"):
        fuse(good, good, mode="magic")
    with pytest.raises(ValueError, match="prior kind"):
        fuse(good, good, kind="disparity")
    with pytest.raises(FrameError, match="same shape"):
        fuse(good, np.ones((3, 4), np.float32))
    bad = good.copy()
    bad[0, 0] = np.inf
    with pytest.raises(FrameError, match="NaN or inf"):
        fuse(bad, good)
    with pytest.raises(NoStereoMatchesError, match="N = 0"):
        fuse(good, np.full((4, 4), np.nan, np.float32))
    with pytest.raises(FrameError, match="positive"):
        fuse(-good, good, mode="inverse", kind="depth")
    with pytest.raises(ValueError, match="space"):
        fit_scale(good, good, space="log")


def test_stereo_pixels_pass_through_the_fused_map_by_default_but_not_in_paper_mode():
    rng = np.random.default_rng(3)
    h, w = 40, 60
    truth = np.linspace(200.0, 260.0, w, dtype=np.float32)[None, :].repeat(h, 0)
    stereo = truth + rng.normal(0, 0.05, truth.shape).astype(np.float32)
    stereo[:, 20:35] = np.nan
    prior = (truth * 1.02 + 3.0).astype(np.float32)  # a prior slightly off in scale
    prior += rng.normal(0, 0.5, truth.shape).astype(np.float32)
    plain = fuse(prior, stereo, mode="robust", keep_stereo=False)
    kept = fuse(prior, stereo, mode="robust")
    answered = np.isfinite(stereo)
    assert np.array_equal(kept.depth[answered], stereo[answered])
    # within the stereo's noise of the truth, where eq. 8 pulls toward the prior's bias
    assert np.abs(kept.depth[answered] - truth[answered]).max() < 5 * 0.05
    assert np.abs(plain.depth[answered] - stereo[answered]).max() > 0.05  # eq. 8 moves them
    np.testing.assert_array_equal(kept.depth[~answered], plain.depth[~answered])
    paper = fuse(prior, stereo, mode="paper")  # eq. 3-8 exactly: no snap
    exact = fuse(prior, stereo, mode="paper", keep_stereo=False)
    np.testing.assert_array_equal(paper.depth, exact.depth)
    assert np.abs(paper.depth[answered] - stereo[answered]).max() > 0.05
