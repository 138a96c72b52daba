"""Depth from disparity: Z = f·B/δ (eq. 2), NaN-safe, float32."""

from __future__ import annotations

import numpy as np
import pytest

from ocfn.depth import depth_from_disparity, disparity_from_depth
from ocfn.rectify import StereoGeometry


def geo(doffs=0.0):
    P = np.zeros((3, 4))
    return StereoGeometry(size=(4, 1), fx_px=4250.0, baseline_mm=4.0, doffs_px=doffs, P1=P, P2=P)


def test_eq2_known_values():
    d = np.array([[80.0, 85.0, np.nan, np.inf, 0.0, -2.0]], np.float32)
    z = depth_from_disparity(d, geo())
    assert z.dtype == np.float32
    assert z[0, 0] == pytest.approx(212.5) and z[0, 1] == pytest.approx(200.0)
    assert np.isnan(z[0, 2:]).all()


def test_doffs_middlebury_convention():
    # Middlebury: Z = baseline * f / (d + doffs)
    z = depth_from_disparity(np.array([10.0]), fx_px=1000.0, baseline_mm=100.0, doffs_px=40.0)
    assert z[0] == pytest.approx(2000.0)
    assert depth_from_disparity(np.array([10.0]), geo(doffs=-10.0))[0] != \
        depth_from_disparity(np.array([10.0]), geo())[0]


def test_round_trip():
    z = np.array([[150.0, 212.5, 500.0, np.nan]])
    d = disparity_from_depth(z, geo(doffs=3.0))
    back = depth_from_disparity(d, geo(doffs=3.0))
    assert np.allclose(back, z, equal_nan=True, rtol=1e-6)


def test_argument_rules():
    with pytest.raises(TypeError, match="either geometry"):
        depth_from_disparity(np.ones(2), geo(), fx_px=1.0)
    with pytest.raises(TypeError, match="need a geometry"):
        depth_from_disparity(np.ones(2))
    with pytest.raises(ValueError, match="fx_px > 0"):
        depth_from_disparity(np.ones(2), fx_px=-1.0, baseline_mm=4.0)
