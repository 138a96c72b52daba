"""Stereo calibration of the binocular camera from chessboard frames.

Each raw frame holds both views side by side; the views are cut out with the ROIs of a layout
(a template calibration file, explicit ROIs, or the reference rig's layout), the chessboard's
inner corners are found in each with sub-pixel accuracy (``findChessboardCornersSB``, then
``cornerSubPix``), each view is calibrated alone for a starting point, and
``stereoCalibrate`` refines both views and their relative pose together. The result is an
ARCHITECTURE §3 calibration whose ``metadata`` carries the fit statistics.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import cv2
import numpy as np

from inspection.errors import CameraError

#: the fewest frames with the board found in both views that give a meaningful stereo fit
MIN_FRAMES = 3


@dataclass(frozen=True)
class Layout:
    """Where the views lie on the sensor: ``raw_size`` (w, h), ROIs (x, y, w, h), pitch (mm)."""

    raw_size: tuple[int, int]
    left_roi: tuple[int, int, int, int]
    right_roi: tuple[int, int, int, int]
    pixel_pitch_mm: float

    @classmethod
    def from_calibration(cls, cal: Any) -> Layout:
        """The layout of an existing calibration (a template)."""
        return cls(tuple(cal.raw_size), tuple(cal.left.roi), tuple(cal.right.roi),
                   float(cal.pixel_pitch_mm))

    @classmethod
    def reference(cls) -> Layout:
        """The reference rig's sensor layout (the virtual rig's): 3072×1300, two 1200² views."""
        from inspection.cameras.virtual.geometry import default_geometry

        g = default_geometry()
        return cls(g.raw_size, g.left.roi, g.right.roi, g.pixel_pitch_mm)


@dataclass
class CalibrationFit:
    """The outcome of :func:`calibrate_stereo`.

    ``rms_px`` is the overall RMS reprojection error of the stereo fit; ``per_frame`` one dict
    per used frame (``name``, ``left_rms_px``, ``right_rms_px``); ``failed`` one dict per frame
    that could not be used (``name``, ``reason``).
    """

    calibration: Any
    rms_px: float
    per_frame: list[dict[str, Any]]
    failed: list[dict[str, str]] = field(default_factory=list)

    @property
    def used(self) -> list[str]:
        """Names of the frames that entered the fit."""
        return [f["name"] for f in self.per_frame]


def parse_board(text: str) -> tuple[int, int]:
    """``"9x6"`` → (9, 6): inner corners per row and per column of the chessboard."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        cols, rows = (int(p) for p in parts)
    except ValueError:
        raise CameraError(f"--board must be COLSxROWS inner corners (e.g. 9x6), got {text!r}") \
            from None
    if cols < 2 or rows < 2:
        raise CameraError(f"--board needs at least 2x2 inner corners, got {cols}x{rows}")
    return cols, rows


def _to_8bit(view: np.ndarray) -> np.ndarray:
    """Stretch a 12/16-bit view to 8 bits between its 0.5 and 99.5 percentiles."""
    if view.dtype == np.uint8:
        return view
    lo, hi = np.percentile(view[::4, ::4], (0.5, 99.5))
    scaled = (view.astype(np.float32) - lo) * (255.0 / max(hi - lo, 1.0))
    return np.clip(scaled, 0, 255).astype(np.uint8)


def find_corners(view: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """Inner corners of a chessboard in one view, sub-pixel, or ``None`` if not found.

    Returns (cols·rows, 1, 2) float32 in the view's pixels, row-major from the corner nearest
    the view's top-left (so both views of a frame list the corners in the same order).
    """
    img = _to_8bit(np.asarray(view))
    # find the board on a half-size copy (fast), fall back to full size, then refine at full
    # size with the gradient-based sub-pixel search
    half = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
    found, corners = cv2.findChessboardCornersSB(half, board, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    if found and corners is not None:
        corners = corners * 2.0 + 0.5  # a half-size pixel i covers full-size pixels 2i, 2i+1
    else:
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE
        found, corners = cv2.findChessboardCornersSB(img, board, flags=flags)
        if not found or corners is None:
            return None
    corners = corners.reshape(-1, 1, 2).astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    # the refinement window must stay inside one square: about a third of the corner spacing
    spacing = float(np.median(np.linalg.norm(np.diff(corners[:board[0], 0], axis=0), axis=1)))
    win = int(max(3, min(15, spacing * 0.33)))
    corners = cv2.cornerSubPix(img, corners, (win, win), (-1, -1), criteria)
    first, last = corners[0, 0], corners[-1, 0]
    if (last - first).sum() < 0:  # detected the other way round: restore top-left first
        corners = corners[::-1].copy()
    return corners


def _object_points(board: tuple[int, int], square_mm: float) -> np.ndarray:
    cols, rows = board
    grid = np.zeros((rows * cols, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_mm
    return grid


def calibrate_stereo(frames: Iterable[tuple[str, np.ndarray]], *, board: tuple[int, int],
                     square_mm: float, layout: Layout, progress: bool = False,
                     metadata: dict[str, Any] | None = None) -> CalibrationFit:
    """Calibrate both views and their relative pose from chessboard frames.

    Parameters
    ----------
    frames : iterable of (name, ndarray (H, W))
        Raw frames (both views), uint8 or uint16; ``name`` identifies a frame in reports.
    board : (cols, rows)
        Inner corners of the chessboard.
    square_mm : float
        Side of one square, mm (sets the scale: the baseline comes out in mm).
    layout : Layout
        Sensor size and view ROIs.
    progress : bool
        Show a progress bar over the frames.
    metadata : dict, optional
        Extra entries for the calibration's ``metadata``.

    Raises
    ------
    CameraError
        Fewer than ``MIN_FRAMES`` frames with the board in both views (each failure is named),
        or a frame of the wrong size.
    """
    from tqdm import tqdm

    from ocfn.calibration import Calibration, ViewCalibration

    if not square_mm > 0:
        raise CameraError(f"--square must be > 0 mm, got {square_mm}")
    obj = _object_points(board, square_mm)
    names, left_pts, right_pts, failed = [], [], [], []
    items = list(frames)
    for name, frame in tqdm(items, desc="corners", unit="frame", disable=not progress):
        frame = np.asarray(frame)
        if frame.ndim != 2 or (frame.shape[1], frame.shape[0]) != tuple(layout.raw_size):
            failed.append({"name": name, "reason": f"frame is {frame.shape[1::-1]} px, the "
                                                   f"layout's raw_size is {layout.raw_size}"})
            continue
        found = []
        for roi in (layout.left_roi, layout.right_roi):
            x, y, w, h = roi
            found.append(find_corners(frame[y:y + h, x:x + w], board))
        missing = [side for side, c in zip(("left", "right"), found, strict=True) if c is None]
        if missing:
            failed.append({"name": name, "reason": f"board not found in the {' and '.join(missing)}"
                                                   " view"})
            continue
        names.append(name)
        left_pts.append(found[0])
        right_pts.append(found[1])
    if len(names) < MIN_FRAMES:
        detail = ("; ".join(f"{f['name']}: {f['reason']}" for f in failed)
                  or f"only {len(items)} frame(s) given")
        raise CameraError(f"calibration needs the {board[0]}x{board[1]} board in both views of "
                          f"at least {MIN_FRAMES} frames, found it in {len(names)} ({detail})")
    size = (layout.left_roi[2], layout.left_roi[3])
    objs = [obj] * len(names)
    flags = cv2.CALIB_FIX_K3
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-10)
    mono = []
    for pts, roi in ((left_pts, layout.left_roi), (right_pts, layout.right_roi)):
        _, K, dist, _, _ = cv2.calibrateCamera(objs, pts, (roi[2], roi[3]), None, None,
                                               flags=flags, criteria=criteria)
        mono.append((K, dist))
    (Kl, dl), (Kr, dr) = mono
    rms, Kl, dl, Kr, dr, R, T, _, _, _, _, per_view = cv2.stereoCalibrateExtended(
        objs, left_pts, right_pts, Kl, dl, Kr, dr, size, None, None,
        flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS, criteria=criteria)
    per_frame = [{"name": n, "left_rms_px": float(e[0]), "right_rms_px": float(e[1])}
                 for n, e in zip(names, np.asarray(per_view).reshape(-1, 2), strict=True)]
    meta = {
        "created_by": "ocfn calibrate",
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z"),
        "fit": {
            "method": "cv2.stereoCalibrate (intrinsics refined, k3 fixed at 0)",
            "board_inner_corners": list(board),
            "square_mm": float(square_mm),
            "rms_px": float(rms),
            "frames_used": len(names),
            "frames_failed": [f["name"] for f in failed],
            "per_frame": per_frame,
        },
    }
    meta.update(metadata or {})
    cal = Calibration(
        raw_size=tuple(layout.raw_size), pixel_pitch_mm=layout.pixel_pitch_mm,
        left=ViewCalibration(roi=tuple(layout.left_roi), K=Kl, dist=dl.ravel()[:5]),
        right=ViewCalibration(roi=tuple(layout.right_roi), K=Kr, dist=dr.ravel()[:5]),
        R=R, T=T.ravel(), metadata=meta)
    return CalibrationFit(cal, float(rms), per_frame, failed)
