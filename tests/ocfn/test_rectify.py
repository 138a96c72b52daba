"""Rectification: maps once per calibration, zero-disparity geometry, validation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ocfn.calibration import Calibration
from ocfn.errors import CalibrationError, FrameError
from ocfn.rectify import Rectifier, clear_cache, get_rectifier, rectified_geometry


def make_cal(*, R=None, T=(-4.0, 0.0, 0.0), dist=(0, 0, 0, 0, 0), cx_right=80.0,
             metadata=None) -> Calibration:
    Kl = [[400.0, 0, 80.0], [0, 400.0, 60.0], [0, 0, 1]]
    Kr = [[401.0, 0, cx_right], [0, 401.0, 61.0], [0, 0, 1]]
    return Calibration.from_dict({
        "format": "ocfn-calibration/1", "raw_size": [340, 130], "pixel_pitch_mm": 0.0024,
        "left": {"roi": [5, 5, 160, 120], "K": Kl, "dist": list(dist)},
        "right": {"roi": [175, 5, 160, 120], "K": Kr, "dist": [0, 0, 0, 0, 0]},
        "R": np.eye(3).tolist() if R is None else R, "T": list(T),
        "metadata": metadata or {},
    })


def test_geometry_and_matrices():
    R = cv2.Rodrigues(np.array([0.002, -0.01, 0.003]))[0].tolist()
    rect = Rectifier(make_cal(R=R, dist=(-0.05, 0.01, 0, 0, 0)))
    assert rect.size == (160, 120)
    assert rect.P1.shape == rect.P2.shape == (3, 4) and rect.Q.shape == (4, 4)
    assert rect.R1.shape == (3, 3) and np.allclose(rect.R1 @ rect.R1.T, np.eye(3))
    geo = rect.geometry
    assert geo.baseline_mm == pytest.approx(4.0, rel=1e-9)
    assert geo.doffs_px == 0.0  # CALIB_ZERO_DISPARITY
    assert geo.fx_px == rect.P1[0, 0]
    assert geo.disparity_for_depth(200.0) == pytest.approx(geo.fx_px * 4.0 / 200.0)
    with pytest.raises(ValueError):
        rect.P1[0, 0] = 1.0


def _project(cal, X, rect):
    """Original pixel (in each view) and rectified pixel of 3-D points X (left camera, mm)."""
    out = []
    for view, rvec, tvec, Rr, Pr in (
            (cal.left, np.zeros(3), np.zeros(3), rect.R1, rect.P1),
            (cal.right, cv2.Rodrigues(cal.R)[0].ravel(), cal.T, rect.R2, rect.P2)):
        px, _ = cv2.projectPoints(X, rvec, tvec, view.K, view.dist)
        rp = cv2.undistortPoints(px, view.K, view.dist, R=Rr, P=Pr)
        out.append((px.reshape(-1, 2), rp.reshape(-1, 2)))
    return out


def test_rectified_rows_agree_and_disparity_is_fB_over_Z():
    R = cv2.Rodrigues(np.array([0.004, -0.01, 0.003]))[0].tolist()
    cal = make_cal(R=R, dist=(-0.05, 0.01, 0, 0, 0))
    rect = Rectifier(cal)
    X = np.array([[x, y, z] for x in (-5.0, 0.0, 5.0) for y in (-4.0, 3.0)
                  for z in (150.0, 250.0)])
    (_, left_r), (_, right_r) = _project(cal, X, rect)
    assert np.abs(left_r[:, 1] - right_r[:, 1]).max() < 1e-6
    # depth along the rectified left axis: Z_r = (R1 @ X)_z
    z_r = (X @ rect.R1.T)[:, 2]
    disparity = left_r[:, 0] - right_r[:, 0]
    assert np.allclose(disparity, rect.geometry.fx_px * rect.geometry.baseline_mm / z_r,
                       rtol=1e-6)


def test_maps_move_a_dot_where_the_geometry_says():
    cal = make_cal(R=cv2.Rodrigues(np.array([0.0, -0.01, 0.005]))[0].tolist(),
                   dist=(-0.05, 0.01, 0, 0, 0))
    rect = Rectifier(cal)
    X = np.array([[1.0, 0.5, 200.0]])
    (px_l, rp_l), (px_r, rp_r) = _project(cal, X, rect)
    for px, rp, idx in ((px_l, rp_l, 0), (px_r, rp_r, 1)):
        img = np.zeros((120, 160), np.float32)
        yy, xx = np.mgrid[:120, :160]
        img[:] = np.exp(-((xx - px[0, 0]) ** 2 + (yy - px[0, 1]) ** 2) / (2 * 2.0 ** 2))
        out = rect.rectify(img, img)[idx]
        w = np.clip(out, 0, None) ** 2
        centre = np.array([(w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()])
        assert np.abs(centre - rp[0]).max() < 0.1


def test_rectify_validates_views():
    rect = Rectifier(make_cal())
    good = np.zeros((120, 160), np.uint8)
    with pytest.raises(FrameError, match="right view is 150x120 px but its calibration ROI is"):
        rect.rectify(good, np.zeros((120, 150), np.uint8))
    with pytest.raises(FrameError, match="uint8, uint16 or float32"):
        rect.rectify(good.astype(np.int32), good)
    bad = good.astype(np.float32)
    bad[3, 3] = np.nan
    with pytest.raises(FrameError, match="NaN or inf"):
        rect.rectify(bad, good.astype(np.float32))
    colour = np.zeros((120, 160, 3), np.uint8)
    assert rect.rectify(colour, colour)[0].shape == (120, 160, 3)


def test_cache_reuses_maps_per_geometry():
    clear_cache()
    a = get_rectifier(make_cal())
    assert get_rectifier(make_cal()) is a
    assert get_rectifier(make_cal(metadata={"depth_range_mm": [100, 300]})) is a
    assert get_rectifier(make_cal(T=(-4.1, 0, 0))) is not a
    assert get_rectifier(make_cal(), alpha=1.0) is not a


def test_baseline_rules():
    with pytest.raises(CalibrationError, match="not mostly along x"):
        Rectifier(make_cal(T=(0.0, -4.0, 0.0)))
    with pytest.raises(CalibrationError, match="must be negative"):
        Rectifier(make_cal(T=(4.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="alpha"):
        Rectifier(make_cal(), alpha=2.0)


def test_rectified_geometry_for_prerectified_pairs():
    cal = make_cal(cx_right=95.5)
    with pytest.raises(CalibrationError, match="equal fx"):
        rectified_geometry(cal)
    d = cal.to_dict()
    d["right"]["K"] = [[400.0, 0, 95.5], [0, 400.0, 60.0], [0, 0, 1]]
    geo = rectified_geometry(Calibration.from_dict(d))
    assert geo.doffs_px == pytest.approx(15.5)
    assert geo.fx_px == 400.0 and geo.baseline_mm == pytest.approx(4.0)
    assert geo.P2[0, 3] == pytest.approx(-400.0 * 4.0)
    assert geo.disparity_for_depth(400.0 * 4.0 / 40.0) == pytest.approx(40.0 - 15.5)
