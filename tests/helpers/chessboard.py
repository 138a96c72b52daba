"""A 9 x 6 inner-corner chessboard seen through a known homography, for the corner tests."""

from __future__ import annotations

import cv2
import numpy as np

INNER = (9, 6)
#: the board's pose in the image: board units (40 per square) to pixels
HOMOGRAPHY = np.array([[0.95, 0.12, 70.3], [-0.08, 0.9, 60.7], [2.0e-4, 1.5e-4, 1.0]])
SQUARE = 40.0


def homography_chessboard(shape: tuple[int, int] = (420, 560), *, supersample: int,
                          dark: float, light: float, surround: float,
                          margin_squares: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The board's image (each pixel the mean of ``supersample``² samples, float64, not yet
    blurred) and its inner corners' true positions (N, 2), px.

    Squares are ``dark`` and ``light``; a light margin of ``margin_squares`` squares runs round
    the board, and ``surround`` lies beyond it.
    """
    ss = supersample
    cols, rows = INNER[0] + 1, INNER[1] + 1
    h_img, w_img = shape
    ys, xs = np.mgrid[0:h_img * ss, 0:w_img * ss]
    pix = np.stack([(xs + 0.5) / ss - 0.5, (ys + 0.5) / ss - 0.5, np.ones_like(xs, float)], -1)
    board = pix @ np.linalg.inv(HOMOGRAPHY).T
    bx = board[..., 0] / board[..., 2] / SQUARE + 1
    by = board[..., 1] / board[..., 2] / SQUARE + 1
    inside = (bx >= 0) & (bx < cols) & (by >= 0) & (by < rows)
    is_dark = inside & ((np.floor(bx) + np.floor(by)) % 2 == 0)
    big = np.where(is_dark, dark, light)
    m = margin_squares
    beyond = ~inside if m == 0 else ~inside & ((bx < -m) | (bx > cols + m) | (by < -m)
                                                | (by > rows + m))
    big = np.where(beyond, surround, big)
    img = big.reshape(h_img, ss, w_img, ss).mean(axis=(1, 3))
    grid = np.mgrid[0:INNER[0], 0:INNER[1]].T.reshape(-1, 2) * SQUARE
    truth = cv2.perspectiveTransform(grid.reshape(-1, 1, 2).astype(np.float64), HOMOGRAPHY)
    return img, truth.reshape(-1, 2)
