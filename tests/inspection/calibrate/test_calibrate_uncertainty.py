"""Stated uncertainties against the spread of repeated fits, with independent and with
correlated corner errors; the frame-clustered covariance itself on a straight-line fit."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from inspection.calibrate import Layout, ViewCorners, calibrate_stereo, make_board
from inspection.calibrate.uncertainty import frame_clustered_covariance
from inspection.cameras import VirtualRig


def _synthetic_corner_sets(rig, n_frames, seed, noise_px, shared_px=0.0):
    """The 9x6 board's corners projected exactly through the rig's calibration at tilted
    poses, plus white Gaussian noise of ``noise_px`` and, with ``shared_px``, an error shared by
    all corners of one view of one frame (a shift of that σ per axis), as a frame's lighting or
    a detector's bias would give."""
    cal = rig.calibration
    board = make_board("9x6", square_mm=4.0)
    obj = board.object_points().astype(np.float64) - np.array([16.0, 10.0, 0.0])
    rng = np.random.default_rng(seed)
    poses = np.random.default_rng(7)  # the same poses in every repetition
    sets = []
    for _ in range(n_frames):
        rvec = np.radians(poses.uniform(-25, 25, 3) * np.array([1, 1, 0.3]))
        tvec = np.array([*poses.uniform(-3, 3, 2), poses.uniform(195, 245)])
        views = []
        for view, R, T in ((cal.left, np.eye(3), np.zeros(3)), (cal.right, cal.R, cal.T)):
            Rv = R @ cv2.Rodrigues(rvec)[0]
            pts, _ = cv2.projectPoints(obj, cv2.Rodrigues(Rv)[0], R @ tvec + T, view.K, view.dist)
            pts = pts + rng.normal(0, noise_px, pts.shape) + rng.normal(0, shared_px, 2)
            views.append(pts.astype(np.float32))
        sets.append(views)
    return board, sets


def _repeated(n_reps, n_frames, noise_px, shared_px=0.0):
    """Fitted values, stated σ and Gauss-Newton σ of baseline, fx (both views), cx, cy, k1,
    T_z, T_y over ``n_reps`` fits with fresh noise."""
    rig = VirtualRig("calibration-board")
    layout = Layout.from_calibration(rig.calibration)
    blank = np.zeros((layout.raw_size[1], layout.raw_size[0]), np.uint8)
    values, stated, gauss = [], [], []
    for seed in range(n_reps):
        board, sets = _synthetic_corner_sets(rig, n_frames, seed, noise_px, shared_px)
        calls = iter(v for views in sets for v in views)

        def detect(_view, board, calls=calls):
            pts = next(calls)
            return ViewCorners(pts, np.arange(board.n_corners), True)

        # the corners are given, not found in an image: there is no image noise to bootstrap
        fit = calibrate_stereo([(f"f{i}", blank) for i in range(len(sets))], board=board,
                               layout=layout, detect=detect, noise_draws=0)
        cal, u = fit.calibration, fit.calibration.metadata["uncertainty"]
        values.append([cal.baseline_mm, cal.left.K[0, 0], cal.right.K[0, 0], cal.left.K[0, 2],
                       cal.right.K[1, 2], cal.left.dist[0], cal.T[2], cal.T[1]])
        for out, s in ((stated, u), (gauss, u["gauss_newton"])):
            out.append([s["baseline_mm"], s["left"]["fx_px"], s["right"]["fx_px"],
                        s["left"]["cx_px"], s["right"]["cy_px"], s["left"]["dist"][0],
                        s["T_mm"][2], s["T_mm"][1]])
    spread = np.std(values, axis=0, ddof=1)
    return np.mean(stated, axis=0) / spread, np.mean(gauss, axis=0) / spread


def test_uncertainties_match_the_spread_of_repeated_fits():
    """Reduced check of metadata.uncertainty (the full one on rendered frames is
    benchmarks/calibration_uncertainty.py): exact corners of the rig's geometry with white noise
    of 0.05 px, fitted 24 times with fresh noise (the spread then known to about 15 %); stated σ
    against the fitted values' spread. With independent corners both covariances hold."""
    stated, gauss = _repeated(24, 8, 0.05)
    assert np.all((stated > 1 / 1.5) & (stated < 1.5)), stated
    assert np.all((gauss > 1 / 1.5) & (gauss < 1.5)), gauss


def test_stated_uncertainties_count_errors_shared_within_a_frame():
    """Each view of each frame also shifted as a whole by 0.05 px (σ per axis): the
    Gauss-Newton σ, which takes every corner as independent, fall short of the spread of the
    baseline and T; the frame-clustered σ that are stated still match it."""
    stated, gauss = _repeated(16, 8, 0.02, shared_px=0.05)
    assert np.all((stated > 1 / 1.5) & (stated < 1.5)), stated
    assert gauss[0] < 1 / 1.5 and gauss[7] < 1 / 1.5, gauss  # baseline, T_y


def test_frame_clustered_covariance_of_a_line_fit():
    """Straight line through clusters of points that share one error each: the clustered
    covariance matches the spread of the slope over repeated fits, within 20 %."""
    rng = np.random.default_rng(3)
    x = np.repeat(np.linspace(-1, 1, 20), 10)
    frames = [slice(10 * i, 10 * i + 10) for i in range(20)]
    J = np.stack([np.ones_like(x), x], axis=1)
    slopes, sigmas = [], []
    for _ in range(300):
        y = 0.5 + 2.0 * x + np.repeat(rng.normal(0, 0.1, 20), 10) + rng.normal(0, 0.02, x.size)
        p, *_ = np.linalg.lstsq(J, y, rcond=None)
        slopes.append(p[1])
        sigmas.append(np.sqrt(frame_clustered_covariance(J, J @ p - y, frames)[1, 1]))
    assert np.mean(sigmas) == pytest.approx(np.std(slopes, ddof=1), rel=0.2)
