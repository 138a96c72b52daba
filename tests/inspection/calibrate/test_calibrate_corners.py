"""Board corners: physical order, sub-pixel accuracy, board texts, views matched."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from inspection.calibrate import (
    Layout,
    ViewCorners,
    detect_chessboard,
    find_corners,
    make_board,
    match_views,
    orient_chessboard,
    parse_board,
)
from inspection.errors import CameraError
from tests.helpers.chessboard import INNER, homography_chessboard


def test_corners_keep_the_board_s_physical_order(board_frames):
    _, _, frames = board_frames
    x, y, w, h = Layout.reference().left_roi
    view = frames[0][1][y:y + h, x:x + w]
    a = find_corners(view, (9, 6))
    b = find_corners(view[::-1, ::-1].copy(), (9, 6))  # the board seen upside down
    assert a is not None and b is not None
    # mapped back into the upright view, the upside-down view's corners come in the same order
    back = np.array([w - 1.0, h - 1.0]) - b.reshape(-1, 2)
    assert np.abs(back - a.reshape(-1, 2)).max() < 0.05
    assert find_corners(view, (5, 4)) is None or find_corners(view, (5, 4)).shape == (20, 1, 2)


def test_reversed_listing_is_put_back_in_physical_order(board_frames):
    """The issue's failure: the detector lists one view's corners from the board's other end."""
    _, _, frames = board_frames
    x, y, w, h = Layout.reference().right_roi
    view = frames[3][1][y:y + h, x:x + w]
    img = view_8bit = cv2.normalize(view, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    raw = detect_chessboard(img, (9, 6))
    forward, ok_f = orient_chessboard(view_8bit, raw, (9, 6))
    backward, ok_b = orient_chessboard(view_8bit, raw[::-1].copy(), (9, 6))
    mirrored, ok_m = orient_chessboard(view_8bit, raw.reshape(6, 9, 2)[:, ::-1].reshape(-1, 1, 2),
                                       (9, 6))
    assert ok_f and ok_b and ok_m
    assert np.array_equal(forward, backward) and np.array_equal(forward, mirrored)


def test_corners_as_accurate_as_opencv_reference():
    """Corners of a chessboard rendered at known sub-pixel positions (a homography), blurred and
    noisy: the product's corners are at least as accurate as findChessboardCorners +
    cornerSubPix 11x11 (OpenCV's reference pipeline)."""
    rng = np.random.default_rng(5)
    inner = INNER
    # squares of 40 board units, 8x supersampling, a light margin of 0.6 squares round the board
    img, truth = homography_chessboard(supersample=8, dark=30.0, light=210.0, surround=90.0,
                                       margin_squares=0.6)
    img = cv2.GaussianBlur(img, (0, 0), 1.2) + rng.normal(0, 2.0, img.shape)
    img = np.clip(img, 0, 255).astype(np.uint8)

    def error(c):  # RMS distance to the true corners, either listing order
        c = c.reshape(-1, 2)
        return min(np.sqrt(((c - truth) ** 2).sum(1).mean()),
                   np.sqrt(((c[::-1] - truth) ** 2).sum(1).mean()))

    ours = find_corners(img, inner)
    ok, ref = cv2.findChessboardCorners(img, inner, cv2.CALIB_CB_ADAPTIVE_THRESH
                                        | cv2.CALIB_CB_NORMALIZE_IMAGE)
    assert ours is not None and ok
    ref = cv2.cornerSubPix(img, ref, (11, 11), (-1, -1),
                           (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    assert error(ours) < 0.05
    assert error(ours) <= error(ref) * 1.05


@pytest.mark.parametrize("text, expected", [("9x6", (9, 6)), ("7X5", (7, 5)), ("4×3", (4, 3))])
def test_parse_board(text, expected):
    assert parse_board(text) == expected


@pytest.mark.parametrize("text", ["9", "9x", "axb", "1x6"])
def test_parse_board_rejects(text):
    with pytest.raises(CameraError, match="--board"):
        parse_board(text)


@pytest.mark.parametrize("text, kw, match", [
    ("charuco:11x8", {}, "--marker"),
    ("charuco:11x8", {"marker_mm": 6.0}, "--marker"),
    ("charuco:11x8", {"marker_mm": 3.0, "dictionary": "DICT_9X9_1"}, "--dictionary"),
    ("charuco:30x30", {"marker_mm": 3.0, "dictionary": "DICT_4X4_50"}, "markers"),
    ("9x6", {"marker_mm": 3.0}, "ChArUco"),
    ("7x7", {}, "square chessboard"),
])
def test_make_board_rejects(text, kw, match):
    with pytest.raises(CameraError, match=match):
        make_board(text, square_mm=5.0, **kw)


def test_views_of_a_board_whose_ends_look_alike_are_matched_by_direction():
    board = make_board("8x6", square_mm=4.0)  # 8 + 6 even: both ends' outer squares alike
    grid = np.mgrid[0:8, 0:6].T.reshape(-1, 1, 2).astype(np.float32) * 30 + 100
    left = ViewCorners(grid, np.arange(48), False)
    right = ViewCorners((grid[::-1] - [40, 0]).astype(np.float32), np.arange(48), False)
    got = match_views(left, right, board)
    assert not isinstance(got, str)
    assert np.allclose(got[1].points - got[0].points, [-40, 0])  # corner i with corner i
    turned = ViewCorners(grid.reshape(6, 8, 2)[:, :, ::-1].reshape(-1, 1, 2) @ np.float32(
        [[0, 1], [-1, 0]]), np.arange(48), False)  # the other view's board at 90°: undecidable
    reason = match_views(left, turned, board)
    assert isinstance(reason, str) and "which way round" in reason
