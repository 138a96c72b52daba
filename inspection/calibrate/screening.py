"""Screens of a stereo calibration's frames: split into views, mismatched pairs, RMS outliers."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from inspection.calibrate.board import Layout

#: a frame is rejected when its RMS exceeds both this many times the median frame RMS ...
REJECT_RATIO = 3.0
#: ... and the median by this many robust standard deviations (1.4826 MAD)
REJECT_SIGMAS = 6.0


def split_frame(frame: Any, layout: Layout) -> tuple[np.ndarray, np.ndarray] | str:
    """The two views of a raw frame or a (left, right) pair, or why they cannot be had.

    The reason is listed beside the frame's name by the caller; sizes read width × height.
    """
    if isinstance(frame, tuple | list) and len(frame) == 2:
        out = []
        for side, img, roi in zip(("left", "right"), frame, (layout.left_roi, layout.right_roi),
                                  strict=True):
            img = np.asarray(img)
            if img.shape[:2] != (roi[3], roi[2]):
                return (f"the {side} image is {img.shape[1]} × {img.shape[0]} px, its view "
                        f"is {roi[2]} × {roi[3]} px")
            out.append(img)
        return out[0], out[1]
    frame = np.asarray(frame)
    raw_w, raw_h = layout.raw_size
    if frame.ndim not in (2, 3) or (frame.shape[1], frame.shape[0]) != (raw_w, raw_h):
        size = (f"{frame.shape[1]} × {frame.shape[0]} px" if frame.ndim in (2, 3)
                else f"an array of shape {frame.shape}")
        return f"the frame is {size}, the layout's raw_size is {raw_w} × {raw_h} px"
    views = []
    for roi in (layout.left_roi, layout.right_roi):
        x, y, w, h = roi
        views.append(frame[y:y + h, x:x + w])
    return views[0], views[1]


def pose_outliers(rl, tl, rr, tr) -> list[tuple[int, float, float]]:
    """Frames whose stereo pose from the two views' own board poses disagrees with the rest.

    For each frame ``R_f = R_r R_lᵀ``, ``T_f = t_r − R_f t_l``; a frame is an outlier when its
    ``T_f`` lies further from the median than max(25 % of the baseline, 8 robust σ) or its
    rotation more than max(5°, 8 robust σ) from the median rotation. Returns (index, dT mm,
    angle deg) of each outlier.
    """
    T_list: list[np.ndarray] = []
    Rs: list[np.ndarray] = []
    for a, b, c, d in zip(rl, tl, rr, tr, strict=True):
        Rl, Rr = cv2.Rodrigues(a)[0], cv2.Rodrigues(c)[0]
        Rf = Rr @ Rl.T
        Rs.append(Rf)
        T_list.append(d.ravel() - Rf @ b.ravel())
    Ts = np.array(T_list)
    T_med = np.median(Ts, axis=0)
    dT = np.linalg.norm(Ts - T_med, axis=1)
    # a rotation near all of them: the one with the smallest summed angle to the others
    ang = np.array([[np.linalg.norm(cv2.Rodrigues(a @ b.T)[0]) for b in Rs] for a in Rs])
    centre = int(np.argmin(np.median(ang, axis=1)))
    dA = np.degrees(ang[centre])
    out: list[int] = []
    for values, floor in ((dT, 0.25 * float(np.linalg.norm(T_med))), (dA, 5.0)):
        mad = 1.4826 * float(np.median(np.abs(values - np.median(values))))
        limit = max(floor, float(np.median(values)) + 8.0 * mad)
        out.extend(int(i) for i in np.where(values > limit)[0])
    return [(i, float(dT[i]), float(dA[i])) for i in sorted(set(out))]


def rms_outliers(errors: np.ndarray) -> list[int]:
    """Frames whose RMS (worse view) stands far above the others' (see ``REJECT_*``)."""
    worst = errors.max(axis=1)
    med = float(np.median(worst))
    mad = 1.4826 * float(np.median(np.abs(worst - med)))
    limit = max(REJECT_RATIO * med, med + REJECT_SIGMAS * mad)
    return [int(i) for i in np.where(worst > limit)[0]]
