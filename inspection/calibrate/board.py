"""Calibration boards (chessboard, ChArUco) and the sensor layout the views are cut from."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from inspection.errors import CameraError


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


@dataclass(frozen=True)
class Board:
    """A calibration board.

    ``kind`` is ``"chessboard"`` (``size`` = inner corners per row and per column) or
    ``"charuco"`` (``size`` = squares per row and per column, ``marker_mm`` the side of the
    ArUco markers, ``dictionary`` an OpenCV predefined dictionary name such as
    ``DICT_5X5_100``). ``square_mm`` sets the scale: the baseline comes out in mm.
    """

    kind: str
    size: tuple[int, int]
    square_mm: float
    marker_mm: float | None = None
    dictionary: str | None = None

    @property
    def inner(self) -> tuple[int, int]:
        """Inner corners per row and per column."""
        if self.kind == "charuco":
            return self.size[0] - 1, self.size[1] - 1
        return self.size

    @property
    def n_corners(self) -> int:
        """Number of inner corners."""
        return self.inner[0] * self.inner[1]

    def label(self) -> str:
        """A short description, e.g. ``9x6 chessboard`` or ``charuco:11x8``."""
        if self.kind == "charuco":
            return f"charuco:{self.size[0]}x{self.size[1]} ({self.dictionary})"
        return f"{self.size[0]}x{self.size[1]}"

    def object_points(self) -> np.ndarray:
        """(n_corners, 3) float32 board coordinates in mm, corner id = row index."""
        cols, rows = self.inner
        grid = np.zeros((rows * cols, 3), np.float32)
        grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * self.square_mm
        return grid

    def cv_charuco(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` of a ChArUco board (mm units)."""
        if self.dictionary is None or self.marker_mm is None:
            raise CameraError(f"the {self.label()} board has no ArUco markers (its marker size "
                              "and dictionary are unset): not a ChArUco board")
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.size, float(self.square_mm), float(self.marker_mm),
                                      dictionary)


def parse_board(text: str) -> tuple[int, int]:
    """``"9x6"`` → (9, 6): inner corners per row and per column of the chessboard."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        cols, rows = (int(p) for p in parts)
    except ValueError:
        raise CameraError(f"--board must be COLSxROWS inner corners (e.g. 9x6) or "
                          f"charuco:COLSxROWS squares, got {text!r}") from None
    if cols < 2 or rows < 2:
        raise CameraError(f"--board needs at least 2x2 inner corners, got {cols}x{rows}")
    return cols, rows


def make_board(text: str, *, square_mm: float, marker_mm: float | None = None,
               dictionary: str | None = None) -> Board:
    """A :class:`Board` from the CLI's ``--board`` text (``9x6`` or ``charuco:11x8``).

    Raises
    ------
    CameraError
        Bad board text, square or marker size, or an unknown dictionary (the value is named).
    """
    if not square_mm > 0:
        raise CameraError(f"--square must be > 0 mm, got {square_mm}")
    if text.lower().startswith("charuco:"):
        cols, rows = parse_board(text.split(":", 1)[1])
        if cols < 3 or rows < 3:
            raise CameraError(f"--board {text!r}: a ChArUco board needs at least 3x3 squares")
        if marker_mm is None or not 0 < marker_mm < square_mm:
            raise CameraError(f"--marker must be given for a ChArUco board, > 0 and smaller "
                              f"than --square {square_mm} mm, got {marker_mm}")
        name = (dictionary or "DICT_5X5_100").upper()
        if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
            raise CameraError(f"--dictionary {dictionary!r} is not an OpenCV ArUco dictionary "
                              "(e.g. DICT_4X4_50, DICT_5X5_100, DICT_6X6_250)")
        board = Board("charuco", (cols, rows), float(square_mm), float(marker_mm), name)
        n_markers = cols * rows // 2
        size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0]
        if n_markers > size:
            raise CameraError(f"--board {text!r} needs {n_markers} markers but {name} holds "
                              f"only {size}")
        return board
    if marker_mm is not None or dictionary is not None:
        raise CameraError("--marker and --dictionary apply to a ChArUco board "
                          "(--board charuco:COLSxROWS)")
    cols, rows = parse_board(text)
    if cols == rows:
        raise CameraError(f"--board {text!r}: a square chessboard ({cols}x{rows} inner corners) "
                          "has no up; use one with different counts (e.g. 9x6) or ChArUco")
    return Board("chessboard", (cols, rows), float(square_mm))


def as_board(board: Board | tuple[int, int], square_mm: float | None) -> Board:
    if isinstance(board, Board):
        return board
    if square_mm is None or not square_mm > 0:
        raise CameraError(f"--square must be > 0 mm, got {square_mm}")
    cols, rows = board
    return Board("chessboard", (cols, rows), float(square_mm))

