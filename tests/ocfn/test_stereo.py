"""Stereo matching: search range from the geometry, SGBM + left-right check, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from ocfn.errors import FrameError, NoStereoMatchesError
from ocfn.rectify import StereoGeometry
from ocfn.stereo import (
    DEFAULT_DEPTH_RANGE_MM,
    DisparityRange,
    StereoParams,
    compute_disparity,
    disparity_range,
    prepare_pair,
    require_matches,
    valid_fraction,
    within_working_range,
)
from tests.helpers.textures import band_limited_texture


def render(h, w, disparity, rng, *, right_disparity=None):
    """12-bit uint16 pair of a textured surface.

    ``right(x) = texture(x + d_R(x))`` where ``d_R`` is the disparity on the right view's grid
    (``right_disparity``, default ``disparity``): point ``x_l`` of the left view appears at
    ``x_l - d``.
    """
    tex = band_limited_texture(rng)
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    d_r = disparity if right_disparity is None else right_disparity
    left, right = tex(xx, yy), tex(xx + d_r, yy)
    sd = left.std()
    out = [np.clip(np.round(2048 + im / sd * 170), 0, 4095).astype(np.uint16)
           for im in (left, right)]
    return out[0], out[1]


GEO = StereoGeometry(size=(1200, 1200), fx_px=4333.3, baseline_mm=4.0, doffs_px=0.0,
                     P1=np.zeros((3, 4)), P2=np.zeros((3, 4)))


def test_disparity_range_from_geometry_and_depth_range():
    r = disparity_range(GEO)  # the documented default
    assert DEFAULT_DEPTH_RANGE_MM == (150.0, 500.0)
    fb = GEO.fx_px * GEO.baseline_mm
    assert r.min_disparity <= fb / 500 - 2 and r.max_disparity >= fb / 150 + 2
    assert r.num_disparities % 16 == 0 and r.num_disparities == 96
    narrow = disparity_range(GEO, (200, 230))
    assert narrow.min_disparity <= fb / 230 - 2 and narrow.max_disparity >= fb / 200 + 2
    assert narrow.num_disparities == 32  # 75.4..86.7 px widened by 2 px: 73..104
    meta = disparity_range(GEO, None, {"depth_range_mm": [200, 230]})
    assert meta == narrow
    assert disparity_range(GEO, (200, 230), {"depth_range_mm": [100, 1000]}) == narrow
    shifted = StereoGeometry(**{**GEO.__dict__, "doffs_px": 10.0})
    assert disparity_range(shifted, (200, 230)).min_disparity == narrow.min_disparity - 10


@pytest.mark.parametrize("bad", [(300, 200), (0, 100), (100, float("nan")), "near", (1, 2, 3)])
def test_disparity_range_rejects_bad_ranges(bad):
    with pytest.raises(ValueError, match="depth_range_mm"):
        disparity_range(GEO, bad)


def test_disparity_range_refuses_absurd_search():
    with pytest.raises(ValueError, match="narrower depth_range_mm"):
        disparity_range(GEO, (5, 1000))
    with pytest.raises(ValueError, match="multiple of 16"):
        DisparityRange(0, 20)


def test_plane_is_matched_to_a_fraction_of_a_pixel(rng):
    left, right = render(120, 200, 23.4, rng)
    disp = compute_disparity(left, right, DisparityRange(16, 16))
    assert disp.dtype == np.float32 and disp.shape == (120, 200)
    core = disp[10:-10, 40:-10]
    assert np.isfinite(core).mean() > 0.99
    assert abs(np.nanmedian(core) - 23.4) < 0.3
    assert np.isnan(disp[:, :16]).all()  # the search window leaves the right view


def test_matches_outside_the_working_depth_range_are_dropped(rng):
    left, right = render(120, 200, 23.4, rng)
    disp = compute_disparity(left, right, DisparityRange(16, 16))
    inside = within_working_range(disp, DisparityRange(16, 16, accept_px=(20.0, 26.0)))
    outside = within_working_range(disp, DisparityRange(16, 16, accept_px=(17.0, 22.0)))
    assert np.array_equal(within_working_range(disp, DisparityRange(16, 16)), disp,
                          equal_nan=True)
    core = (slice(10, -10), slice(40, -10))
    assert np.isfinite(inside[core]).mean() > 0.99
    assert np.isnan(outside[core]).mean() > 0.99  # 23.4 px lies 1.4 px beyond 22 px
    with pytest.raises(ValueError, match="accept_px"):
        DisparityRange(16, 16, accept_px=(30.0, 20.0))


def test_search_range_remembers_the_working_interval():
    search = disparity_range(GEO, (190.0, 400.0))
    low, high = search.accept_px
    assert low == pytest.approx(GEO.fx_px * 4.0 / 400.0)
    assert high == pytest.approx(GEO.fx_px * 4.0 / 190.0)
    assert search.min_disparity < low and search.max_disparity > high


def test_input_kinds_accepted(rng):
    left, right = render(80, 120, 20.0, rng)
    search = DisparityRange(16, 16)
    ref = compute_disparity(left, right, search)
    for conv in (lambda a: a.astype(np.float32),
                 lambda a: np.dstack([a, a, a]),
                 lambda a: (a >> 4).astype(np.uint8)):
        out = compute_disparity(conv(left), conv(right), search)
        assert abs(np.nanmedian(out[5:-5, 40:]) - np.nanmedian(ref[5:-5, 40:])) < 0.2


def test_prepare_pair_common_scale(rng):
    a = rng.integers(0, 4096, (50, 60)).astype(np.uint16)
    la, ra = prepare_pair(a, a // 2)
    assert la.dtype == np.uint8 and la.mean() > ra.mean() + 50  # one map for both views
    u8 = rng.integers(0, 255, (5, 5)).astype(np.uint8)
    assert prepare_pair(u8, u8)[0] is not None and np.array_equal(prepare_pair(u8, u8)[0], u8)


def test_bad_inputs(rng):
    a = np.zeros((40, 60), np.uint16)
    with pytest.raises(FrameError, match="left view is 60x40 px but right view is 50x40 px"):
        compute_disparity(a, np.zeros((40, 50), np.uint16), DisparityRange(0, 16))
    nan = a.astype(np.float32)
    nan[1, 1] = np.inf
    with pytest.raises(FrameError, match="NaN or inf"):
        compute_disparity(nan, a, DisparityRange(0, 16))
    with pytest.raises(FrameError, match="dtype"):
        compute_disparity(a.astype(np.int64), a, DisparityRange(0, 16))


def test_no_texture_gives_all_nan_and_a_clear_error():
    flat = np.full((60, 90), 1000, np.uint16)
    disp = compute_disparity(flat, flat, DisparityRange(0, 16))
    assert np.isnan(disp).all() and valid_fraction(disp) == 0.0
    with pytest.raises(NoStereoMatchesError, match="0.000 %"):
        require_matches(disp)
    ok = np.ones((4, 4), np.float32)
    assert require_matches(ok) is ok
    ok[:3] = np.nan
    with pytest.raises(NoStereoMatchesError):
        require_matches(ok, min_fraction=0.5)


@pytest.mark.parametrize("lr_check", ["internal", "full"])
def test_left_right_check_removes_the_occluded_strip(rng, lr_check):
    h, w = 100, 220
    d_r = np.full((h, w), 20.0)
    d_r[20:80, 80:140] = 30.0  # a box in front (x_left 110..170): it hides x_left 100..110
    left, right = render(h, w, None, rng, right_disparity=d_r)
    disp = compute_disparity(left, right, DisparityRange(16, 32), StereoParams(lr_check=lr_check))
    box = disp[30:70, 120:160]
    assert abs(np.nanmedian(box) - 30) < 0.3
    occluded = disp[30:70, 101:109]
    assert np.isnan(occluded).mean() > 0.7
    background = disp[30:70, 50:95]
    assert np.isfinite(background).mean() > 0.95


def test_params_validation():
    with pytest.raises(ValueError, match="odd"):
        StereoParams(block_size=4)
    with pytest.raises(ValueError, match="mode"):
        StereoParams(mode="fast")
    with pytest.raises(ValueError, match="lr_check"):
        StereoParams(lr_check="both")
    with pytest.raises(ValueError, match="p1 < p2"):
        StereoParams(p1=40, p2=32)


def test_the_full_left_right_check_keeps_the_right_of_the_view(rng):
    # the right view's own pass is blind in its last min+num columns unless padded there: the
    # left pixels whose partners lie in them are seen by both views and must keep their match
    h, w = 80, 200
    left, right = render(h, w, None, rng, right_disparity=np.full((h, w), 20.0))
    search = DisparityRange(16, 32)
    full = compute_disparity(left, right, search, StereoParams(lr_check="full"))
    internal = compute_disparity(left, right, search, StereoParams(lr_check="internal"))
    right_part = (slice(10, -10), slice(w - 60, w - 10))
    assert np.isfinite(internal[right_part]).mean() > 0.95
    assert np.isfinite(full[right_part]).mean() > 0.95
    assert np.nanmedian(np.abs(full[right_part] - 20.0)) < 0.3
