"""Sub-pixel refinement: unbiased on fronto-parallel and slanted planes, mask kept."""

from __future__ import annotations

import numpy as np
import pytest

from ocfn.bspline import coefficients as bspline_coefficients
from ocfn.errors import FrameError
from ocfn.refine import RefineParams, refine_disparity, refine_with_mask
from ocfn.stereo import DisparityRange, compute_disparity
from tests.helpers.textures import band_limited_texture, render_surface


def render(h, w, right_disparity, rng, *, noise=0.0, gain=1.0, offset=0.0):
    """12-bit pair; ``right(x) = texture(x + d_R(x))`` with d_R on the right view's grid."""
    tex = band_limited_texture(rng)
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    left, right = tex(xx, yy), tex(xx + right_disparity, yy)
    sd = left.std()
    out = []
    for im, g, o in ((left, 1.0, 0.0), (right, gain, offset)):
        im = 2048 + im / sd * 400
        im = g * im + o + rng.normal(0, noise, im.shape)
        out.append(np.clip(np.round(im), 0, 4095).astype(np.uint16))
    return out[0], out[1]


CORE = (slice(12, -12), slice(40, -12))


def test_fronto_parallel_plane_unbiased_at_every_fraction(rng):
    raw_errors, refined_errors = [], []
    for frac in np.arange(0.0, 1.0, 0.1):
        true = 20.0 + frac
        left, right = render(100, 220, true, rng, noise=2.0)
        sgbm = compute_disparity(left, right, DisparityRange(16, 16))
        refined = refine_disparity(left, right, sgbm)
        assert np.isfinite(refined[CORE]).mean() > 0.98
        raw_errors.append(np.nanmean(sgbm[CORE]) - true)
        refined_errors.append(np.nanmean(refined[CORE]) - true)
    refined_errors = np.abs(refined_errors)
    assert refined_errors.max() < 0.01, refined_errors
    assert np.abs(raw_errors).max() > 0.03  # SGBM's parabola locks to whole pixels
    assert np.abs(raw_errors).max() > 5 * refined_errors.max()


def test_slanted_plane_follows_the_slope(rng):
    h, w = 100, 240
    a, b = 18.0, 0.02  # d_L(x_l) = a + b x_l, about 0.02 px per px (a steep incline)
    xx = np.arange(w, dtype=np.float64)[None, :].repeat(h, 0)
    d_right = (a + b * xx) / (1 - b)  # the same surface on the right view's grid
    left, right = render(h, w, d_right, rng, noise=1.0)
    truth = a + b * xx
    sgbm = compute_disparity(left, right, DisparityRange(16, 16))
    refined = refine_disparity(left, right, sgbm)
    err = (refined - truth)[CORE]
    assert abs(np.nanmean(err)) < 0.01
    assert np.nanstd(err) < 0.05
    # the fitted slope is right: disparity belongs to its own left pixel
    ok = np.isfinite(refined[CORE])
    slope = np.polyfit(xx[CORE][ok], refined[CORE][ok], 1)[0]
    assert slope == pytest.approx(b, abs=5e-4)


def test_gain_and_offset_between_views_do_not_bias(rng):
    left, right = render(100, 220, 20.37, rng, noise=1.0, gain=1.15, offset=-150.0)
    sgbm = compute_disparity(left, right, DisparityRange(16, 16))
    refined = refine_disparity(left, right, sgbm)
    assert abs(np.nanmean(refined[CORE]) - 20.37) < 0.01


def test_a_contrast_falling_off_across_one_view_is_equalised(rng):
    # vignetting-like: the right view's contrast falls by up to 80 % across it; the zero-mean
    # normalised data term (normalise=True) keeps the per-pixel error at the noise
    h, w, true = 100, 240, 20.37
    tex = band_limited_texture(rng)
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    left_tex, right_tex = tex(xx, yy), tex(xx + true, yy)
    sd = left_tex.std()
    gain = 1.0 - 0.8 * (xx / w) ** 2
    left = np.clip(np.round(2048 + left_tex / sd * 400 + rng.normal(0, 1, xx.shape)), 0, 4095)
    right = np.clip(np.round(gain * (2048 + right_tex / sd * 400) + rng.normal(0, 1, xx.shape)),
                    0, 4095)
    left, right = left.astype(np.uint16), right.astype(np.uint16)
    sgbm = compute_disparity(left, right, DisparityRange(16, 16))
    err = {}
    for normalise in (False, True):
        refined = refine_disparity(left, right, sgbm, RefineParams(normalise=normalise))
        err[normalise] = (refined - true)[CORE]
    rms = {k: float(np.sqrt(np.nanmean(e ** 2))) for k, e in err.items()}
    assert np.isfinite(err[True]).mean() > 0.99
    assert rms[True] < 0.01 and rms[True] < 0.2 * rms[False], rms
    assert abs(np.nanmean(err[True])) < 0.01


def test_equalise_contrast_gives_unit_local_contrast(rng):
    from ocfn.refine.prefilter import equalise_contrast, prefilter

    tex = band_limited_texture(rng)
    yy, xx = np.mgrid[:120, :160].astype(np.float64)
    image = (2048 + 300 * tex(xx, yy) * (0.2 + xx / 160)).astype(np.float32)  # contrast ramp
    plain = prefilter(image)  # normalise off by default
    out = prefilter(image, normalise=True)
    np.testing.assert_allclose(out, equalise_contrast(plain, 15), rtol=1e-6, atol=1e-6)
    import cv2
    local = np.sqrt(cv2.blur(out * out, (15, 15)))[20:-20, 20:-20]
    assert np.abs(local - 1).max() < 0.3  # unit wherever the view has contrast
    raw_local = np.sqrt(cv2.blur(plain * plain, (15, 15)))[20:-20, 20:-20]
    assert raw_local.max() / raw_local.min() > 3  # the ramp it took out
    flat = equalise_contrast(np.zeros((20, 20), np.float32), 15)
    assert np.all(flat == 0)  # a view without contrast stays zero, no division by zero


def test_mask_kept_and_bad_starts_rejected(rng):
    left, right = render(80, 160, 20.5, rng)
    start = np.full((80, 160), 20.4, np.float32)
    start[:, :30] = np.nan
    start[40:50, 60:70] = 25.0  # 4.5 px off: cannot converge within max_change
    refined = refine_disparity(left, right, start, RefineParams(on_reject="nan"))
    assert np.isnan(refined[:, :30]).all()
    assert np.isnan(refined[40:50, 60:70]).all()
    good = refined[5:35, 80:-10]
    assert np.abs(good - 20.5).max() < 0.05
    assert np.array_equal(np.isnan(refine_disparity(left, right, start)), np.isnan(refined))
    kept = refine_disparity(left, right, start, RefineParams(on_reject="keep"))  # start stays
    assert np.isnan(kept[:, :30]).all()
    assert np.array_equal(kept[40:50, 60:70], start[40:50, 60:70])
    assert np.abs(kept[5:35, 80:-10] - 20.5).max() < 0.05
    assert np.isnan(refine_disparity(left, right, np.full((80, 160), np.nan))).all()


def test_flat_image_is_rejected_not_invented():
    flat = np.full((60, 100), 1000, np.uint16)
    out = refine_disparity(flat, flat, np.full((60, 100), 20.0, np.float32),
                           RefineParams(on_reject="nan"))
    assert np.isnan(out).all()


def test_bspline_interpolates_and_is_exact_on_cubics():
    x = np.arange(40, dtype=np.float32)
    img = np.tile(np.sin(0.3 * x), (3, 1)).astype(np.float32)
    a = bspline_coefficients(img)
    assert np.allclose(a[0][:, 5:-5], img[:, 5:-5], atol=1e-5)  # passes through the samples
    n, f = 17, 0.37
    value = a[0][1, n] + a[1][1, n] * f + a[2][1, n] * f**2 + a[3][1, n] * f**3
    assert value == pytest.approx(np.sin(0.3 * (n + f)), abs=2e-4)


def test_input_validation(rng):
    a = np.zeros((20, 30), np.float32)
    with pytest.raises(FrameError, match="equal shapes"):
        refine_disparity(a, a, np.zeros((20, 31)))
    bad = a.copy()
    bad[0, 0] = np.nan
    with pytest.raises(FrameError, match="NaN or inf"):
        refine_disparity(bad, a, a)
    with pytest.raises(ValueError, match="odd"):
        RefineParams(window=4)
    with pytest.raises(ValueError, match="iterations"):
        RefineParams(iterations=0)
    with pytest.raises(ValueError, match="on_reject"):
        RefineParams(on_reject="drop")
    with pytest.raises(ValueError, match="normalise"):
        RefineParams(normalise="on")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="second_look"):
        RefineParams(second_look=1)  # type: ignore[arg-type]


def banded_plane(rng):
    """A textured plane at 20.3 px with a textureless band on the object (scene x 80..160, soft
    edges), and an SGBM-like start 0.2 px off on the band, unknown in the first 30 columns."""
    tex = band_limited_texture(rng)
    yy, xx = np.mgrid[:80, :200].astype(np.float64)
    scale = 400.0 / tex(xx, yy).std()

    def printed(u, v):
        ramp = np.clip((np.abs(u - 120.0) - 40.0) / 5.0, 0.0, 1.0)  # 0 inside the band
        return 2048 + scale * tex(u, v) * (0.5 - 0.5 * np.cos(np.pi * ramp))

    left = np.round(printed(xx, yy)).astype(np.uint16)
    right = np.round(printed(xx + 20.3, yy)).astype(np.uint16)
    start = np.full((80, 200), 20.3, np.float32)
    start[:, 80:160] = 20.5
    start[:, :30] = np.nan
    return left, right, start


def test_rejected_pixels_do_not_bias_region_means_by_default(rng):
    # a textured plane at 20.3 px with a textureless band on the object (scene x 80..160, soft
    # edges): the refinement cannot refine the band, where an SGBM-like start is 0.2 px off;
    # kept, those start values bias the region's mean
    left, right, start = banded_plane(rng)
    region = (slice(10, 70), slice(40, 190))
    default = refine_disparity(left, right, start)
    assert np.isnan(default[10:70, 100:140]).all()
    assert abs(np.nanmean(default[region]) - 20.3) < 0.002
    kept = refine_disparity(left, right, start, RefineParams(on_reject="keep"))
    assert np.nanmean(kept[region]) - 20.3 > 0.02


@pytest.mark.parametrize(
    "params", [RefineParams(), RefineParams(on_reject="keep", max_spread=None)]
)
def test_result_does_not_depend_on_the_row_strips(rng, monkeypatch, params):
    # The work runs per strip of rows with half a window either side: a strip height that
    # puts strip borders inside every window, and a single strip, must agree to rounding.
    import ocfn.refine.driver as refine

    yy = np.mgrid[:90, :150][0]
    truth = (20.3 + 0.02 * yy).astype(np.float32)  # a slope along y crosses the strip borders
    left, right = render(90, 150, truth, rng, noise=2.0)
    start = np.round(truth * 4) / 4
    start[30:40, 50:60] = 23.0  # an edge for the spread test
    start[60:75, :] = np.nan  # strips without anything to refine
    monkeypatch.setattr(refine, "_STRIP", 1000)
    whole = refine_disparity(left, right, start, params)
    for rows in (5, 13):
        monkeypatch.setattr(refine, "_STRIP", rows)
        strips = refine_disparity(left, right, start, params)
        assert np.array_equal(np.isnan(strips), np.isnan(whole))
        np.testing.assert_allclose(strips, whole, rtol=0, atol=1e-5)
    assert np.isfinite(whole).mean() > 0.5


@pytest.mark.parametrize("axis", ["x", "y"])
def test_steep_slanted_plane_is_refined_not_rejected(rng, axis):
    # 0.3 px/px: the start disparities spread by ~2.7 px over a 9 px window; the constant
    # window rejects almost all of it, the affine window refines it without bias
    h, w = 110, 200
    slope = 0.3

    def plane(x, y):
        return 40.0 + slope * ((x - 120) if axis == "x" else (y - 55))

    left, right, truth = render_surface(h, w, plane, rng)
    sgbm = compute_disparity(left, right, DisparityRange(16, 48))
    core = (slice(12, -12), slice(80, -12))
    assert np.isfinite(sgbm[core]).mean() > 0.95
    refined = refine_disparity(left, right, sgbm)
    err = (refined - truth)[core]
    assert np.isfinite(err).mean() > 0.95
    assert abs(np.nanmean(err)) < 0.01
    assert np.nanstd(err) < 0.15
    old = refine_disparity(left, right, sgbm, RefineParams(model="constant"))
    assert np.isfinite(old[core]).mean() < 0.5


def test_curved_surface_follows_its_shape(rng):
    # a paraboloid (slopes up to ~0.2 px/px, second derivative 0.004 px/px^2); a plane fitted
    # over the 9x9 window is off at its centre by the quadratic's window mean,
    # k (mean u^2 + mean v^2) = 0.002 * 2 * 20/3 = 0.027 px: the first-order shape function's
    # known limit on curvature (no other bias)
    h, w = 110, 200

    def bowl(x, y):
        return 30.0 + 0.002 * ((x - 130) ** 2 + (y - 55) ** 2)

    left, right, truth = render_surface(h, w, bowl, rng)
    sgbm = compute_disparity(left, right, DisparityRange(16, 48))
    core = (slice(12, -12), slice(80, -12))
    refined = refine_disparity(left, right, sgbm)
    err = (refined - truth)[core]
    assert np.isfinite(err).mean() > 0.95
    assert abs(np.nanmean(err) - 0.002 * 2 * 20 / 3) < 0.01
    assert np.nanpercentile(np.abs(err), 99) < 0.2


def occluded_step(rng, h=90, w=220, x0=120, d_back=20.0, d_front=26.0):
    """Background at ``d_back`` left of ``x0``, a nearer object at ``d_front`` from ``x0`` on:
    the ``d_front - d_back`` px of background left of the object's edge are hidden in the right
    view. Returns the 12-bit views, x on the grid, the true disparity and the occluded mask."""
    tex_b, tex_f = band_limited_texture(rng), band_limited_texture(rng)
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    front_l = xx >= x0
    left = np.where(front_l, tex_f(xx, yy), tex_b(xx, yy))
    front_r = xx + d_front >= x0  # the right pixel sees the object where it covers it
    right = np.where(front_r, tex_f(xx + d_front, yy), tex_b(xx + d_back, yy))
    views = [np.clip(np.round(2048 + im / left.std() * 400 + rng.normal(0, 1.0, im.shape)),
                     0, 4095).astype(np.uint16) for im in (left, right)]
    truth = np.where(front_l, d_front, d_back)
    occluded = (xx >= x0 - (d_front - d_back)) & ~front_l
    return views, xx, truth, occluded


def test_step_edge_with_an_occluded_strip(rng):
    # background at 20 px left of x0 = 120, a nearer object at 26 px from x0 on: the 6 px of
    # background left of the object's edge are hidden in the right view (occluded)
    w, x0 = 220, 120
    views, xx, truth, occluded = occluded_step(rng, w=w, x0=x0)
    sgbm = compute_disparity(*views, DisparityRange(16, 16))
    refined = refine_disparity(*views, sgbm)
    rows = slice(12, -12)
    err = np.abs(refined - truth)[rows]
    seen = ~occluded[rows] & (xx[rows] >= 50) & (xx[rows] < w - 12)
    # the answers off the occluded strip are right: (almost) nothing between the two depths
    answered = err[seen & np.isfinite(err)]
    assert np.percentile(answered, 99) < 0.15  # the pre-blur mixes the surfaces within ~2 px
    assert np.mean(answered > 0.5) < 0.002
    # the occluded strip is (almost) never matched: SGBM answers part of it, the refinement
    # rejects nearly all of that (here 4.5 % of it stays, 1.8 % at the nearer depth)
    hidden = np.abs(refined - truth)[rows][occluded[rows]]
    assert np.isfinite(hidden).mean() < 0.1
    assert np.mean(hidden > 0.2) < 0.05
    # the visible pixels are answered, except within the pre-filter's reach of the strip
    # (its 15 px local mean sees the two surfaces differently in the two views, a residual
    # far above this clean pair's noise: rejected as matching nothing)
    far = seen & (np.abs(xx[rows] - (x0 - 3)) > 12)
    assert np.isfinite(refined[rows][far]).mean() > 0.95


@pytest.mark.parametrize("strip", [64, 7])
def test_plane_only_where_used_changes_nothing(rng, monkeypatch, strip):
    # The affine model computes its plane only on the pixels that use it (the spread ones
    # for their centre value, the shifted windows' centres for their slopes); on every
    # pixel, as a plain whole-strip computation does, the disparities are the same, bit
    # for bit: a slant, a step with an occluded strip and image borders in one scene.
    import ocfn.refine.driver as refine

    h, w = 96, 200

    def scene(x, y):
        return np.where(x < 110, 30.0 + 0.25 * (y - 48) / 10, 36.0 + 0.2 * (x - 110) / 4)

    left, right, _ = render_surface(h, w, scene, rng)
    sgbm = compute_disparity(left, right, DisparityRange(16, 48))
    monkeypatch.setattr(refine, "_STRIP", strip)
    compact = refine_disparity(left, right, sgbm)
    monkeypatch.setattr(refine, "_COMPACT", False)
    whole = refine_disparity(left, right, sgbm)
    assert np.isfinite(whole).mean() > 0.5
    np.testing.assert_array_equal(compact, whole)


def test_start_mode_keeps_unrefined_starts_and_says_which(rng):
    # the textureless band of a printed plane cannot be refined: "start" keeps SGBM's value
    # there and the mask says it is not refined; "nan" drops it; both refine the rest alike
    left, right, start = banded_plane(rng)
    views = (left, right)
    dropped, refined_nan = refine_with_mask(*views, start, RefineParams(on_reject="nan"))
    kept, refined = refine_with_mask(*views, start, RefineParams(on_reject="start"))
    np.testing.assert_array_equal(refined, refined_nan)
    np.testing.assert_array_equal(refined, np.isfinite(dropped))  # "nan": answered = refined
    band = (slice(10, 70), slice(100, 140))
    assert not refined[band].any()
    np.testing.assert_array_equal(kept[band], start[band])  # the start value, untouched
    np.testing.assert_array_equal(kept[refined], dropped[refined])
    assert np.isnan(kept[:, :30]).all() and not refined[:, :30].any()  # no start, no answer
    np.testing.assert_array_equal(  # the plain call gives the same disparity
        refine_disparity(*views, start, RefineParams(on_reject="start")), kept)


def test_start_mode_still_drops_the_occluded_strip(rng):
    # a pixel that matches nothing (hidden in the right view) gets no value in "start" mode:
    # only pixels the refinement could not model keep SGBM's start
    views, _, truth, occluded = occluded_step(rng)
    start = np.where(occluded, truth.max(), truth).astype(np.float32)  # SGBM-like fattening
    start[:, :24] = np.nan
    out, refined = refine_with_mask(*views, start, RefineParams(on_reject="start"))
    rows = slice(12, -12)
    # without the check at the start values 82 % of the strip kept the fattened 26 px; with it
    # 13 % (pixels next to the object, whose 3x3 neighbourhood holds matching object pixels;
    # a few are refined, as with on_reject="nan")
    assert np.isfinite(out[rows][occluded[rows]]).mean() < 0.15
    assert refined[rows][occluded[rows]].mean() < 0.1  # 8 % here
    unrefined = np.isfinite(out) & ~refined
    assert unrefined.any()  # some pixels keep their start (edge windows that fit nothing)
    np.testing.assert_array_equal(out[unrefined], start[unrefined])
