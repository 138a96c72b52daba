"""Match verification: distinct matches kept; matches in noise, along horizontal edges dropped."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ocfn.errors import FrameError
from ocfn.verify import VerifyParams, distinct_matches, match_ratio

#: a strict setting: small window, two shifts, half the cost of the nearest shift at most
STRICT = VerifyParams(window=9, shifts_px=(2, 3), max_ratio=0.5)


def textured_pair(rng, h=120, w=200, shift=12):
    """A blurred random texture and its copy shifted by ``shift`` px, 12-bit, light noise."""
    base = cv2.GaussianBlur(rng.normal(0, 1, (h, w + shift)), (0, 0), 1.2)
    base = 2048 + base / base.std() * 300
    left = base[:, :w] + rng.normal(0, 4, (h, w))  # x_right = x_left - shift
    right = base[:, shift:] + rng.normal(0, 4, (h, w))
    return (np.clip(np.round(left), 0, 4095).astype(np.uint16),
            np.clip(np.round(right), 0, 4095).astype(np.uint16))


def test_true_matches_of_a_texture_are_kept(rng):
    left, right = textured_pair(rng)
    disparity = np.full(left.shape, 12.0, np.float32)
    disparity[:, :20] = np.nan
    ratio = match_ratio(left, right, disparity)
    inner = ratio[15:-15, 35:-15]
    assert np.nanmax(inner) < 0.2
    kept = distinct_matches(left, right, disparity)
    assert np.isnan(kept[:, :20]).all()
    assert np.array_equal(kept[15:-15, 35:-15], disparity[15:-15, 35:-15])
    assert kept.dtype == np.float32


def test_a_wrong_disparity_on_a_texture_is_dropped(rng):
    left, right = textured_pair(rng)
    wrong = np.full(left.shape, 21.0, np.float32)  # 9 px off: costs like any other shift
    kept = distinct_matches(left, right, wrong)
    # the default is loose (weak real textures must survive): most pixels go, not all
    assert np.isnan(kept[15:-15, 40:-15]).mean() > 0.75
    assert np.isnan(distinct_matches(left, right, wrong, STRICT)[15:-15, 40:-15]).mean() > 0.99


def test_matches_in_pure_noise_are_dropped(rng):
    # plain paper: the only texture is independent sensor noise in each view
    h, w = 120, 200
    left = np.clip(np.round(2500 + rng.normal(0, 30, (h, w))), 0, 4095).astype(np.uint16)
    right = np.clip(np.round(2500 + rng.normal(0, 30, (h, w))), 0, 4095).astype(np.uint16)
    disparity = np.full((h, w), 15.0, np.float32)
    kept = distinct_matches(left, right, disparity)
    assert np.isnan(kept[15:-15, 30:-15]).mean() > 0.75
    assert np.isnan(distinct_matches(left, right, disparity, STRICT)[15:-15, 30:-15]).mean() > 0.99


def test_a_horizontal_edge_gives_no_disparity(rng):
    # a stroke along x: every shift along the epipolar line fits equally well
    h, w = 120, 200
    rows = np.where((np.arange(h) // 20) % 2 == 0, 1000.0, 3000.0)[:, None]
    scene = cv2.GaussianBlur(np.repeat(rows, w, axis=1), (0, 0), 1.5)
    left = np.round(scene + rng.normal(0, 4, (h, w))).astype(np.uint16)
    right = np.round(scene + rng.normal(0, 4, (h, w))).astype(np.uint16)
    disparity = np.full((h, w), 10.0, np.float32)
    kept = distinct_matches(left, right, disparity)
    assert np.isnan(kept[15:-15, 30:-15]).mean() > 0.75
    assert np.isnan(distinct_matches(left, right, disparity, STRICT)[15:-15, 30:-15]).mean() > 0.99


def test_a_flat_image_has_no_ratio():
    flat = np.full((40, 60), 1000, np.uint16)
    disparity = np.full((40, 60), 5.0, np.float32)
    assert np.isnan(match_ratio(flat, flat, disparity)).all()
    assert np.isnan(distinct_matches(flat, flat, disparity)).all()


def test_validation(rng):
    left, right = textured_pair(rng, h=40, w=60)
    with pytest.raises(FrameError, match="equal shapes"):
        match_ratio(left, right[:, :50], np.zeros((40, 60), np.float32))
    bad = left.astype(np.float32)
    bad[0, 0] = np.nan
    with pytest.raises(FrameError, match="NaN"):
        match_ratio(bad, right, np.zeros((40, 60), np.float32))
    with pytest.raises(FrameError, match="2-D"):
        match_ratio(left[None], right, np.zeros((40, 60), np.float32))
    with pytest.raises(ValueError, match="window"):
        VerifyParams(window=4)
    with pytest.raises(ValueError, match="shifts_px"):
        VerifyParams(shifts_px=(0,))
    with pytest.raises(ValueError, match="shifts_px"):
        VerifyParams(shifts_px=())
    with pytest.raises(ValueError, match="max_ratio"):
        VerifyParams(max_ratio=1.5)
    with pytest.raises(ValueError, match="sigma"):
        VerifyParams(sigma=-1)
    with pytest.raises(ValueError, match="highpass"):
        VerifyParams(highpass=4)
    with pytest.raises(ValueError, match="normalise"):
        VerifyParams(normalise="yes")
    assert VerifyParams(normalise=True) != VerifyParams()
    assert VerifyParams() == VerifyParams()
    assert VerifyParams(window=9) != VerifyParams()


def test_prefiltered_views_give_the_same_result(rng):
    from ocfn.refine import RefineParams, prefilter_pair, refine_disparity

    left, right = textured_pair(rng)
    start = np.full(left.shape, 12.2, np.float32)
    start[:, :20] = np.nan
    views = prefilter_pair(left, right)
    np.testing.assert_array_equal(match_ratio(*views, start, prefiltered=True),
                                  match_ratio(left, right, start))
    np.testing.assert_array_equal(refine_disparity(*views, start, RefineParams(), prefiltered=True),
                                  refine_disparity(left, right, start))
    with pytest.raises(FrameError, match="float32"):
        match_ratio(left, right, start, prefiltered=True)
    with pytest.raises(FrameError, match="float32"):
        refine_disparity(left, right, start, prefiltered=True)


def test_ratio_does_not_depend_on_the_row_strips(rng, monkeypatch):
    # the costs run per strip of rows with half a window either side
    import ocfn.verify as verify

    left, right = textured_pair(rng)
    disparity = np.full(left.shape, 12.0, np.float32)
    disparity[40:60, 50:120] = 15.0  # wrong matches
    disparity[:, :20] = np.nan
    monkeypatch.setattr(verify, "_STRIP", 1000)
    whole = match_ratio(left, right, disparity)
    for rows in (3, 16):
        monkeypatch.setattr(verify, "_STRIP", rows)
        strips = match_ratio(left, right, disparity)
        assert np.array_equal(np.isnan(strips), np.isnan(whole))
        np.testing.assert_allclose(strips, whole, rtol=1e-5, atol=1e-7)
