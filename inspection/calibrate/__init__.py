"""Stereo calibration of the binocular camera from chessboard or ChArUco frames.

Each raw frame holds both views side by side (or a frame is a pair of separate view images); the
views are cut out with the ROIs of a layout (a template calibration file, explicit ROIs, or the
reference rig's layout) and the board is found in each:

* a **chessboard**: ``findChessboardCornersSB`` (``findChessboardCorners`` where it fails),
  then ``cornerSubPix`` with a window that holds the four squares around each corner. The
  corners are then put in one **physical** order, decided from the board itself: the grid's
  handedness (a board is seen from its printed side) and, on a board whose ``cols + rows``
  (inner corners) is odd, the colour of the squares (corner 0 is the end whose outer corner
  square is dark). On a board whose two ends look alike, the right view is ordered
  like the left one from the stereo geometry (the views see the board the same way up); a frame
  whose views cannot be matched either way is dropped and named.
* a **ChArUco** board (opencv-contrib ``aruco``): corner ids are unique; the corners seen in
  both views enter the stereo fit.

Each view is calibrated alone for a starting point; frames whose per-view board poses disagree
with the other frames' stereo pose (mismatched pairs) are dropped and named; ``stereoCalibrate``
refines both views and their relative pose; frames whose RMS stands far above the others are
rejected (named) and the fit is repeated without them. The parameters' standard uncertainties
come from the joint fit's Jacobian (a covariance clustered by frame), with the derived σ of the
baseline and of the rectified focal length. The result is an ARCHITECTURE §3 calibration whose
``metadata`` carries the fit statistics (``metadata.fit``) and the uncertainties
(``metadata.uncertainty``).

Modules: :mod:`~inspection.calibrate.board` (boards, layout), :mod:`~inspection.calibrate.corners`
(corners in physical order, the two views matched), :mod:`~inspection.calibrate.screening`
(frame screens), :mod:`~inspection.calibrate.fit` (the fit, the RMS gate) and
:mod:`~inspection.calibrate.uncertainty`.
"""

from inspection.calibrate.board import Board, Layout, make_board, parse_board
from inspection.calibrate.corners import (
    MIN_CHARUCO_CORNERS,
    ViewCorners,
    colour_phase,
    detect_chessboard,
    detect_view,
    find_corners,
    match_views,
    orient_chessboard,
)
from inspection.calibrate.fit import FIT_K3, MIN_FRAMES, CalibrationFit, calibrate_stereo, rms_gate
from inspection.calibrate.screening import REJECT_RATIO, REJECT_SIGMAS
from inspection.calibrate.uncertainty import stereo_uncertainty

__all__ = ["FIT_K3", "MIN_CHARUCO_CORNERS", "MIN_FRAMES", "REJECT_RATIO", "REJECT_SIGMAS", "Board",
           "CalibrationFit", "Layout", "ViewCorners", "calibrate_stereo", "colour_phase",
           "detect_chessboard", "detect_view", "find_corners", "make_board", "match_views",
           "orient_chessboard", "parse_board", "rms_gate", "stereo_uncertainty"]
