"""Board corners in one view, in the board's physical order, and the two views matched.

A chessboard's corners come from ``findChessboardCornersSB`` (``findChessboardCorners`` where it
fails) refined by ``cornerSubPix``; they are put in one physical order decided from the board
itself (handedness, then the square colours on a board whose ``cols + rows`` is odd); where a
board's two ends look alike the undecided view is turned to agree with the other view. A ChArUco
board's corners carry ids: the corners seen in both views are kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from inspection.calibrate.board import Board

#: the fewest corners seen in both views for a ChArUco frame to enter the stereo fit
MIN_CHARUCO_CORNERS = 8


def stretch_limits(view: np.ndarray) -> tuple[float, float] | None:
    """The values :func:`to_8bit` maps to 0 and 255 (the 0.5 and 99.5 percentiles of a grey
    12/16-bit view); ``None`` for an 8-bit view, which is used as it is."""
    if view.dtype == np.uint8:
        return None
    lo, hi = np.percentile(view[::4, ::4], (0.5, 99.5))
    return float(lo), float(hi)


def to_8bit(view: np.ndarray, limits: tuple[float, float] | None = None) -> np.ndarray:
    """Stretch a 12/16-bit view to 8 bits between its 0.5 and 99.5 percentiles (or between the
    ``limits`` given: a part of a view stretched as the whole view was)."""
    if view.ndim == 3:
        view = cv2.cvtColor(view, cv2.COLOR_BGR2GRAY)
    if view.dtype == np.uint8:
        return view
    lo, hi = limits if limits is not None else stretch_limits(view)  # type: ignore[misc]
    scaled = (view.astype(np.float32) - lo) * (255.0 / max(hi - lo, 1.0))
    return np.clip(scaled, 0, 255).astype(np.uint8)


# -- chessboard corners ---------------------------------------------------------------------

def detect_chessboard(img: np.ndarray, inner: tuple[int, int]) -> np.ndarray | None:
    """The detector's chessboard corners in an 8-bit view, sub-pixel, in the detector's order.

    ``findChessboardCornersSB`` finds the board (on a half-size copy of a view 800 px or more
    across, for speed, at full size otherwise; at full size with ``CALIB_CB_EXHAUSTIVE`` where
    that fails), and
    ``findChessboardCorners`` where SB fails altogether. ``cornerSubPix`` then refines every
    corner at full size with a half-window of a third of the smallest corner spacing, so the
    window holds the four squares around the corner and never a neighbouring corner.
    Returns (N, 1, 2) float32 or ``None``.
    """
    corners: np.ndarray | None = None
    if min(img.shape[:2]) >= 800:
        half = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2),
                          interpolation=cv2.INTER_AREA)
        found, c = cv2.findChessboardCornersSB(half, inner, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
        if found and c is not None:
            corners = c * 2.0 + 0.5  # a half-size pixel i covers full-size pixels 2i, 2i+1
    else:
        found, c = cv2.findChessboardCornersSB(img, inner, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
        if found and c is not None:
            corners = c
    if corners is None:
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        found, c = cv2.findChessboardCornersSB(img, inner, flags=flags)
        if found and c is not None:
            corners = c
    if corners is None:
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, c = cv2.findChessboardCorners(img, inner, flags=flags)
        if not found or c is None:
            return None
        corners = c
    return refine_chessboard(img, corners, inner)


def refine_chessboard(img: np.ndarray, corners: np.ndarray, inner: tuple[int, int]
                      ) -> np.ndarray:
    """``cornerSubPix`` on every corner of a full grid (any order of its rows), in an 8-bit view.

    The half-window is a third of the smallest corner spacing (2 to 25 px), so the window holds
    the four squares around the corner and never a neighbouring corner. Returns (N, 1, 2)
    float32; the input is not changed.
    """
    corners = np.array(corners, np.float32).reshape(-1, 1, 2)
    cols, rows = inner
    grid = corners.reshape(rows, cols, 2)
    spacing = min(float(np.linalg.norm(np.diff(grid, axis=1), axis=2).min()),
                  float(np.linalg.norm(np.diff(grid, axis=0), axis=2).min()))
    win = int(max(2, min(25, spacing / 3.0)))
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    return cv2.cornerSubPix(img, corners, (win, win), (-1, -1), criteria)


def _handed(grid: np.ndarray) -> float:
    """Sign of the grid's handedness in the image (x right, y down): row × column direction."""
    row = (grid[:, -1] - grid[:, 0]).sum(axis=0)
    col = (grid[-1, :] - grid[0, :]).sum(axis=0)
    return float(row[0] * col[1] - row[1] * col[0])


def colour_phase(img: np.ndarray, corners: np.ndarray, inner: tuple[int, int]) -> float:
    """How much darker the squares of corner 0's colour class are than the others.

    Samples the centre of every square between inner corners; the squares ``(a, b)`` with
    ``a + b`` even (the class of the outer square at corner 0) against the others. Returns
    ``(mean_odd − mean_even) / (p95 − p5)`` of the samples: about +1 when corner 0's outer
    square is dark, −1 when it is light.
    """
    cols, rows = inner
    grid = corners.reshape(rows, cols, 2).astype(np.float32)
    # square centres between inner corners (a, b) .. (a+1, b+1), plus four points halfway
    # towards its corners, so a stray pixel does not decide
    quad = np.stack([grid[:-1, :-1], grid[:-1, 1:], grid[1:, :-1], grid[1:, 1:]])
    centre = quad.mean(axis=0)
    samples = [centre] + [0.5 * (centre + q) for q in quad]
    pts = np.stack(samples, axis=0).reshape(-1, 2)
    vals = cv2.remap(img.astype(np.float32), pts[:, 0].reshape(-1, 1),
                     pts[:, 1].reshape(-1, 1), cv2.INTER_LINEAR).reshape(5, rows - 1, cols - 1)
    vals = np.median(vals, axis=0)
    b, a = np.mgrid[0:rows - 1, 0:cols - 1]
    even = (a + b) % 2 == 0  # squares (a+1, b+1) in the full grid: same class as (0, 0)
    spread = float(np.percentile(vals, 95) - np.percentile(vals, 5))
    if spread <= 0 or even.all() or not even.any():
        return 0.0
    return float(vals[~even].mean() - vals[even].mean()) / spread


def orient_chessboard(img: np.ndarray, corners: np.ndarray, inner: tuple[int, int]
                      ) -> tuple[np.ndarray, bool]:
    """Put a chessboard's corners in the board's physical order.

    First the handedness (rows reversed where the grid is listed mirror-wise), then, on a board
    whose ``cols + rows`` is odd, the colour phase (the list reversed so that corner 0's outer
    square is dark). Returns the reordered corners and whether the order was decided from the
    board itself (``False`` on a board whose two ends look alike, or a colour test too weak).
    """
    cols, rows = inner
    grid = corners.reshape(rows, cols, 2)
    if _handed(grid) < 0:
        grid = grid[:, ::-1]
    out = grid.reshape(-1, 1, 2)
    if (cols + rows) % 2 == 0:
        return np.ascontiguousarray(out), False
    phase = colour_phase(img, out, inner)
    if phase < 0:
        out = out[::-1]
    return np.ascontiguousarray(out), abs(phase) > 0.3


def find_corners(view: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """Inner corners of a chessboard in one view, sub-pixel, physical order, or ``None``.

    Returns (cols·rows, 1, 2) float32 in the view's pixels, ordered from the board itself (see
    :func:`orient_chessboard`), so both views of a frame list the corners in the same order.
    """
    img = to_8bit(np.asarray(view))
    inner = (board[0], board[1])
    corners = detect_chessboard(img, inner)
    if corners is None:
        return None
    return orient_chessboard(img, corners, inner)[0]


@dataclass
class ViewCorners:
    """The board found in one view: image points, the ids of their board corners, and whether
    their order was decided from the board itself."""

    points: np.ndarray  # (N, 1, 2) float32, px in the view
    ids: np.ndarray  # (N,) int, rows of Board.object_points()
    oriented: bool = True


def detect_view(view: np.ndarray, board: Board) -> ViewCorners | None:
    """Find ``board`` in one view; ``None`` when it is not found (enough of it, for ChArUco)."""
    img = to_8bit(np.asarray(view))
    if board.kind == "charuco":
        detector = cv2.aruco.CharucoDetector(board.cv_charuco())
        corners, ids, _, _ = detector.detectBoard(img)
        if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
            return None
        return ViewCorners(corners.reshape(-1, 1, 2).astype(np.float32),
                           ids.ravel().astype(int), True)
    raw = detect_chessboard(img, board.inner)
    if raw is None:
        return None
    points, oriented = orient_chessboard(img, raw, board.inner)
    return ViewCorners(points, np.arange(board.n_corners), oriented)


def _row_direction(points: np.ndarray, inner: tuple[int, int]) -> np.ndarray:
    cols, rows = inner
    grid = points.reshape(rows, cols, 2)
    d = (grid[:, -1] - grid[:, 0]).sum(axis=0) + (grid[-1, :] - grid[0, :]).sum(axis=0)
    return d / max(float(np.linalg.norm(d)), 1e-9)


def match_views(left: ViewCorners, right: ViewCorners, board: Board
                ) -> tuple[ViewCorners, ViewCorners] | str:
    """The two views' corners in one physical order, or the reason they cannot be matched.

    ChArUco: the corners seen in both views. Chessboard: where both views' order came from the
    board itself it stands; otherwise the undecided view is turned to agree with the other one's
    direction across the board (the views of a stereo rig see the board the same way up).
    """
    if board.kind == "charuco":
        common = np.intersect1d(left.ids, right.ids)
        if len(common) < MIN_CHARUCO_CORNERS:
            return (f"only {len(common)} ChArUco corners seen in both views "
                    f"(at least {MIN_CHARUCO_CORNERS} needed)")
        lpos = {int(k): i for i, k in enumerate(left.ids)}
        rpos = {int(k): i for i, k in enumerate(right.ids)}
        lsel = np.array([lpos[int(c)] for c in common])
        rsel = np.array([rpos[int(c)] for c in common])
        return (ViewCorners(left.points[lsel], common, True),
                ViewCorners(right.points[rsel], common, True))
    if left.oriented and right.oriented:
        return left, right
    cos = float(_row_direction(left.points, board.inner) @ _row_direction(right.points,
                                                                          board.inner))
    if abs(cos) < 0.5:
        return ("cannot tell which way round the board lies in the two views (its ends look "
                f"alike and the views' board directions differ by {np.degrees(np.arccos(cos)):.0f}"
                "°)")
    if cos > 0:
        return left, right
    if right.oriented:  # keep the view whose order the board decided
        return ViewCorners(left.points[::-1].copy(), left.ids, True), right
    return left, ViewCorners(right.points[::-1].copy(), right.ids, left.oriented)

