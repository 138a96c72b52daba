"""The corners' sensor-noise part: the pixel noise from a view, the corners' bootstrap, and the
repeatability it gives a calibration."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from inspection.calibrate import Layout, calibrate_stereo, detect_view, make_board
from inspection.calibrate.noise import PixelNoise, corner_noise, pixel_noise
from tests.helpers.chessboard import homography_chessboard


def _board_light(shape=(420, 560)) -> np.ndarray:
    """A noise-free 12-bit-scale chessboard (9 x 6 inner corners) seen through a homography."""
    img, _ = homography_chessboard(shape, supersample=4, dark=300.0, light=2600.0,
                                   surround=1200.0)
    return cv2.GaussianBlur(img, (0, 0), 1.3).astype(np.float32)


def _exposed(light: np.ndarray, noise: PixelNoise, rng: np.random.Generator) -> np.ndarray:
    frame = light + noise.sigma(light) * rng.standard_normal(light.shape).astype(np.float32)
    return np.clip(np.rint(frame), 0, 4095).astype(np.uint16)


def test_the_pixel_noise_is_read_from_the_view():
    """Shot and read noise of a known sensor, on a view of flat patches and a chessboard."""
    rng = np.random.default_rng(1)
    truth = PixelNoise(offset_dn2=-20.0, shot_dn=0.4)
    model = pixel_noise(_exposed(_board_light(), truth, rng))
    levels = np.array([300.0, 1200.0, 2600.0], np.float32)  # dark squares, surround, light
    # each level within 12 % (the dark end is extrapolated along the line: 8 % off here) ...
    np.testing.assert_allclose(model.sigma(levels), truth.sigma(levels), rtol=0.12)
    # ... and what a corner's window sees, dark and light squares alike, within 3 %
    square_var = lambda m: float(np.mean(m.sigma(levels[[0, 2]]) ** 2))  # noqa: E731
    assert square_var(model) == pytest.approx(square_var(truth), rel=0.03)


def test_the_corner_bootstrap_predicts_the_scatter_of_fresh_captures():
    """The bootstrap on one capture gives the corners' variance that 24 fresh noise draws of the
    same board actually show (within the two estimates' sampling, ±20 %)."""
    rng = np.random.default_rng(2)
    board = make_board("9x6", square_mm=4.0)
    light = _board_light()
    truth = PixelNoise(offset_dn2=4.0, shot_dn=0.4)
    first = _exposed(light, truth, rng)
    found = detect_view(first, board)
    assert found is not None
    variances, model = corner_noise(first, found, board, draws=8, rng=rng)
    predicted = float(variances.mean())
    captures = []
    for _ in range(24):
        again = detect_view(_exposed(light, truth, rng), board)
        assert again is not None
        captures.append(again.points.reshape(-1, 2))
    spread = np.stack(captures).var(axis=0, ddof=1).mean()
    assert 0.005 ** 2 < spread < 0.2 ** 2
    assert predicted == pytest.approx(spread, rel=0.2)
    assert model.shot_dn == pytest.approx(0.4, rel=0.15)


def test_a_calibration_states_its_repeatability_beside_its_uncertainty(board_frames):
    """The rig's seven board poses: the sensor-noise σ come out below the stated σ (which also
    hold the corners' fixed errors) and above zero; noise_draws=0 leaves them out."""
    rig, _, frames = board_frames
    layout = Layout.from_calibration(rig.calibration)
    board = make_board("9x6", square_mm=4.0)
    u = calibrate_stereo(frames, board=board, layout=layout).calibration.metadata["uncertainty"]
    noise = u["sensor_noise"]
    assert 0.002 < noise["corner_noise_px"]["left"] < u["residual_rms_px"]
    for key in ("baseline_mm", "rectified_focal_px"):
        assert 0 < noise[key] < u[key]
    assert noise["pixel_noise_dn2"]["left"]["shot_per_dn"] > 0
    bare = calibrate_stereo(frames, board=board, layout=layout, noise_draws=0)
    assert "sensor_noise" not in bare.calibration.metadata["uncertainty"]


def test_the_repeatability_agrees_with_calibrations_of_the_same_poses_captured_again():
    """The virtual rig's board at 8 fixed poses, rendered once and exposed with 12 noise seeds:
    the mean stated sensor-noise σ of baseline, rectified focal length, fx, cx, cy and T_y lies
    within a factor 1.5 of the spread of the 12 calibrations (the spread itself is known to
    about ±21 %, 1 σ). ``benchmarks/calibration_uncertainty.py --jitter 0`` does the same on 16
    poses and 32 seeds for all 18 parameters."""
    from inspection.cameras import VirtualRig
    from ocfn.rectify import Rectifier

    rig = VirtualRig("calibration-board", seed=0)
    layout = Layout.from_calibration(rig.calibration)
    board = make_board("9x6", square_mm=4.0)
    light = [rig.render(frame_index=i)[0] for i in (1, 2, 3, 4, 5, 8, 9, 12)]
    keys = ("baseline_mm", "rectified_focal_px", "left.fx_px", "left.cx_px", "right.cy_px",
            "T_y_mm")

    def values(cal, u):
        return {"baseline_mm": (cal.baseline_mm, u["baseline_mm"]),
                "rectified_focal_px": (Rectifier(cal).geometry.fx_px, u["rectified_focal_px"]),
                "left.fx_px": (cal.left.K[0, 0], u["left"]["fx_px"]),
                "left.cx_px": (cal.left.K[0, 2], u["left"]["cx_px"]),
                "right.cy_px": (cal.right.K[1, 2], u["right"]["cy_px"]),
                "T_y_mm": (cal.T[1], u["T_mm"][1])}

    runs = []
    for seed in range(12):
        rng = np.random.default_rng(500 + seed)
        frames = [(f"pose{i}", rig.sensor.expose(e, exposure_ms=rig.exposure_ms, gain=rig.gain,
                                                 rng=rng)) for i, e in enumerate(light)]
        cal = calibrate_stereo(frames, board=board, layout=layout).calibration
        runs.append(values(cal, cal.metadata["uncertainty"]["sensor_noise"]))
    for key in keys:
        fitted = np.array([r[key][0] for r in runs])
        stated = np.mean([r[key][1] for r in runs])
        assert 1 / 1.5 <= stated / fitted.std(ddof=1) <= 1.5, key
