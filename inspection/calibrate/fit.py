"""The stereo fit: both views and their relative pose from board frames, with quality gates."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import cv2
import numpy as np

from inspection.calibrate.board import Board, Layout, as_board
from inspection.calibrate.corners import ViewCorners, detect_view, match_views
from inspection.calibrate.noise import DRAWS, corner_noise
from inspection.calibrate.screening import pose_outliers, rms_outliers, split_frame
from inspection.calibrate.uncertainty import stereo_uncertainty
from inspection.errors import CameraError

#: the fewest frames with the board found in both views that give a meaningful stereo fit
MIN_FRAMES = 3
#: whether k3 is fitted by default
FIT_K3 = False


@dataclass
class CalibrationFit:
    """The outcome of :func:`calibrate_stereo`.

    ``rms_px`` is the overall RMS reprojection error of the stereo fit; ``per_frame`` one dict
    per used frame (``name``, ``left_rms_px``, ``right_rms_px``); ``failed`` one dict per frame
    that could not be used (``name``, ``reason``), rejected frames included; ``rejected`` the
    names of the frames left out of the final fit because their RMS stood far above the rest.
    """

    calibration: Any
    rms_px: float
    per_frame: list[dict[str, Any]]
    failed: list[dict[str, str]] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)

    @property
    def used(self) -> list[str]:
        """Names of the frames that entered the fit."""
        return [f["name"] for f in self.per_frame]

    def worst(self, n: int = 3) -> list[dict[str, Any]]:
        """The ``n`` used frames with the largest RMS (either view), worst first."""
        key = lambda f: max(f["left_rms_px"], f["right_rms_px"])  # noqa: E731
        return sorted(self.per_frame, key=key, reverse=True)[:n]


_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-10)


def _flags(fit_k3: bool) -> int:
    return 0 if fit_k3 else cv2.CALIB_FIX_K3


def _roi(roi: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """A fresh (x, y, w, h) tuple of a layout's ROI (the layout may hold a list)."""
    return roi[0], roi[1], roi[2], roi[3]


def _mono(objs, pts, size, fit_k3: bool):
    _, K, dist, rvecs, tvecs = cv2.calibrateCamera(objs, pts, size, None, None,
                                                   flags=_flags(fit_k3),
                                                   criteria=_CRITERIA)
    return K, dist, rvecs, tvecs


def calibrate_stereo(frames: Iterable[tuple[str, Any]], *, board: Board | tuple[int, int],
                     square_mm: float | None = None, layout: Layout, progress: bool = False,
                     metadata: dict[str, Any] | None = None,
                     detect: Callable[[np.ndarray, Board], ViewCorners | None] | None = None,
                     fit_k3: bool = FIT_K3, noise_draws: int = DRAWS) -> CalibrationFit:
    """Calibrate both views and their relative pose from board frames.

    Parameters
    ----------
    frames : iterable of (name, frame)
        Raw frames (an ndarray (H, W), both views, uint8 or uint16) or pairs ``(left, right)``
        of separate view images (each the size of its ROI); ``name`` identifies a frame.
    board : Board or (cols, rows)
        The board (a (cols, rows) tuple is a chessboard of that many inner corners).
    square_mm : float, optional
        Side of one square, mm, when ``board`` is a tuple.
    layout : Layout
        Sensor size and view ROIs.
    progress : bool
        Show a progress bar over the frames.
    metadata : dict, optional
        Extra entries for the calibration's ``metadata``.
    detect : callable, optional
        The per-view detector (default :func:`detect_view`); tests pass a wrapped one.
    fit_k3 : bool
        Fit the third radial coefficient k3 too (default :data:`FIT_K3`); else it is held at 0.
    noise_draws : int
        Noise fields per view for the corners' sensor-noise variance
        (:func:`inspection.calibrate.noise.corner_noise`), from which
        ``metadata.uncertainty.sensor_noise`` states the repeatability; 0 leaves it out.

    Raises
    ------
    CameraError
        Fewer than ``MIN_FRAMES`` usable frames (each failure is named), or a bad square size.
    """
    from tqdm import tqdm

    from ocfn.calibration import Calibration, ViewCalibration

    board = as_board(board, square_mm)
    detect = detect or detect_view
    obj_all = board.object_points()
    names: list[str] = []
    left_pts, right_pts, objs, ids_all = [], [], [], []
    found: list[tuple[Any, tuple[ViewCorners, ViewCorners]]] = []  # (frame, matched corners)
    failed: list[dict[str, str]] = []
    items = list(frames)
    for name, frame in tqdm(items, desc="corners", unit="frame", disable=not progress):
        views = split_frame(frame, layout)
        if isinstance(views, str):
            failed.append({"name": name, "reason": views})
            continue
        found_l, found_r = detect(views[0], board), detect(views[1], board)
        if found_l is None or found_r is None:
            missing = [side for side, c in (("left", found_l), ("right", found_r)) if c is None]
            failed.append({"name": name, "reason": f"board not found in the {' and '.join(missing)}"
                                                   " view"})
            continue
        matched = match_views(found_l, found_r, board)
        if isinstance(matched, str):
            failed.append({"name": name, "reason": matched})
            continue
        left, right = matched
        found.append((frame, matched))
        names.append(name)
        ids_all.append(np.asarray(left.ids))
        objs.append(obj_all[left.ids])
        left_pts.append(left.points)
        right_pts.append(right.points)

    def need(count: int) -> None:
        if count < MIN_FRAMES:
            detail = ("; ".join(f"{f['name']}: {f['reason']}" for f in failed)
                      or f"only {len(items)} frame(s) given")
            raise CameraError(f"calibration needs the {board.label()} board in both views of "
                              f"at least {MIN_FRAMES} frames, found it in {count} ({detail})")

    need(len(names))
    lsize = (layout.left_roi[2], layout.left_roi[3])
    rsize = (layout.right_roi[2], layout.right_roi[3])
    # per-view starting points; the stereo pose of each frame from the two views' board poses
    Kl, dl, rl, tl = _mono(objs, left_pts, lsize, fit_k3)
    Kr, dr, rr, tr = _mono(objs, right_pts, rsize, fit_k3)
    keep = list(range(len(names)))
    for i, dT, dA in pose_outliers(rl, tl, rr, tr):
        failed.append({"name": names[i], "reason": "the two views do not show the board in the "
                       f"same place (this frame's stereo pose is {dT:.3g} mm / {dA:.2g}° from the "
                       "other frames'): mismatched views?"})
        keep.remove(i)
    rejected: list[str] = []
    while True:
        need(len(keep))
        o = [objs[i] for i in keep]
        lp = [left_pts[i] for i in keep]
        rp = [right_pts[i] for i in keep]
        Kl, dl, _, _ = _mono(o, lp, lsize, fit_k3)
        Kr, dr, _, _ = _mono(o, rp, rsize, fit_k3)
        # the cv2 stub types the R and T outputs of stereoCalibrateExtended as required arrays
        # (stereoCalibrate's as optional); OpenCV takes None and allocates them
        rms, Kl, dl, Kr, dr, R, T, _, _, rvecs, tvecs, per_view = cv2.stereoCalibrateExtended(
            o, lp, rp, Kl, dl, Kr, dr, lsize, None, None,  # type: ignore[call-overload]
            flags=_flags(fit_k3) | cv2.CALIB_USE_INTRINSIC_GUESS, criteria=_CRITERIA)
        errors = np.asarray(per_view).reshape(-1, 2)
        bad = rms_outliers(errors)
        if not bad or len(keep) - len(bad) < MIN_FRAMES:
            break
        med = float(np.median(errors.max(axis=1)))
        for i in sorted(bad, reverse=True):
            n = names[keep[i]]
            rejected.append(n)
            failed.append({"name": n, "reason": f"rejected: frame RMS {errors[i].max():.3g} px, "
                           f"far above the median {med:.3g} px (refitted without it)"})
            del keep[i]
    used = [names[i] for i in keep]
    per_frame = [{"name": n, "left_rms_px": float(e[0]), "right_rms_px": float(e[1])}
                 for n, e in zip(used, errors, strict=True)]
    noise_var, pixel_models = None, None
    if noise_draws > 0:  # the sensor-noise part of the corners, on the frames that were kept
        rng = np.random.default_rng(0)
        noise_var, pixel_models = [], []
        for i in keep:
            frame, corners = found[i]
            views = split_frame(frame, layout)
            assert not isinstance(views, str), "these views were cut out once already"
            (vl, ml), (vr, mr) = (corner_noise(v, c, board, draws=noise_draws, rng=rng)
                                  for v, c in zip(views, corners, strict=True))
            noise_var.append((vl, vr))
            pixel_models.append((ml, mr))
    uncertainty = stereo_uncertainty(
        o, lp, rp, Kl, dl, Kr, dr, R, T, rvecs, tvecs, lsize, ids=[ids_all[i] for i in keep],
        inner=board.inner, fit_k3=fit_k3, corner_noise_var=noise_var, pixel_noise=pixel_models)
    meta: dict[str, Any] = {
        "created_by": "ocfn calibrate",
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z"),
        "fit": {
            "method": "cv2.stereoCalibrate (intrinsics refined, "
                      f"{'k3 fitted' if fit_k3 else 'k3 fixed at 0'})",
            "board": board.label(),
            "board_inner_corners": list(board.inner),
            "square_mm": float(board.square_mm),
            "rms_px": float(rms),
            "frames_used": len(used),
            "frames_failed": [f["name"] for f in failed],
            "frames_rejected": rejected,
            "per_frame": per_frame,
        },
        "uncertainty": uncertainty,
    }
    if board.kind == "charuco":
        meta["fit"]["marker_mm"] = board.marker_mm
        meta["fit"]["dictionary"] = board.dictionary
    meta.update(metadata or {})
    cal = Calibration(
        raw_size=(layout.raw_size[0], layout.raw_size[1]), pixel_pitch_mm=layout.pixel_pitch_mm,
        left=ViewCalibration(roi=_roi(layout.left_roi), K=Kl, dist=dl.ravel()[:5]),
        right=ViewCalibration(roi=_roi(layout.right_roi), K=Kr, dist=dr.ravel()[:5]),
        R=R, T=T.ravel(), metadata=meta)
    return CalibrationFit(cal, float(rms), per_frame, failed, rejected)




def rms_gate(fit: CalibrationFit, max_rms_px: float, *, limit: str = "the limit") -> str | None:
    """Why ``fit`` fails the overall RMS limit (naming its worst frames), or ``None`` if it passes.

    The one gate of ``ocfn calibrate`` (``--max-rms-px``) and of a recipe's calibration capture;
    ``limit`` names the limit in the message.
    """
    if fit.rms_px <= max_rms_px:
        return None
    worst = ", ".join(f"{f['name']} ({max(f['left_rms_px'], f['right_rms_px']):.3g} px)"
                      for f in fit.worst(3))
    return (f"the fit's RMS reprojection error {fit.rms_px:.3g} px is above {limit} "
            f"{max_rms_px:g} px; worst frames: {worst}")
