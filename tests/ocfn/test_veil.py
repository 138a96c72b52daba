"""The veil of unfocused light: taken out of a frame, measured from a bright target, read from
the calibration, applied by the pipeline and by ``ocfn veil``."""

from __future__ import annotations

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from inspection.cli import main
from ocfn.calibration import Calibration, load_calibration, save_calibration
from ocfn.errors import CalibrationError, FrameError
from ocfn.pipeline import PipelineOptions, run_pipeline
from ocfn.veil import Veil, disc, measure_veil, remove_veil, veil_from_metadata
from tests.helpers.stereo_scene import calibration, raw_frame

ROIS = ((10, 10, 220, 180), (250, 10, 220, 180))
SHAPE = (200, 480)  # a small raw frame: two views and a gap


def _light(rng: np.random.Generator) -> np.ndarray:
    """Collected light L (DN): a blurred texture inside the two ROIs, zero elsewhere."""
    light = np.zeros(SHAPE, np.float32)
    for x, y, w, h in ROIS:
        tex = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 2.0)
        light[y:y + h, x:x + w] = 300.0 + 2500.0 * (tex - tex.min()) / np.ptp(tex)
    return light


def _exposed(light: np.ndarray, veil: Veil, rng: np.random.Generator,
             noise_dn: float = 2.0) -> np.ndarray:
    """``b + η L + (1 − η) K_D ⊛ L`` plus Gaussian noise, as a 12-bit frame."""
    spread = cv2.filter2D(light, -1, disc(veil.diameter_px), borderType=cv2.BORDER_CONSTANT)
    frame = (veil.black_level_dn + veil.efficiency * light
             + (1.0 - veil.efficiency) * spread + rng.normal(0.0, noise_dn, light.shape))
    return np.clip(np.rint(frame), 0, 4095).astype(np.uint16)


def test_removing_the_veil_leaves_the_focused_light():
    rng = np.random.default_rng(4)
    veil = Veil(efficiency=0.74, diameter_px=160.0, black_level_dn=64.0)
    light = _light(rng)
    frame = _exposed(light, veil, rng)
    cleaned = remove_veil(frame, ROIS, veil)
    assert cleaned.dtype == np.uint16 and cleaned.shape == frame.shape
    focused = veil.black_level_dn + veil.efficiency * light
    inside = light > 0
    veil_dn = frame.astype(float) - focused
    left_over = cleaned.astype(float) - focused
    # the veil is hundreds of DN; what is left is a few DN, within the noise of 2 DN
    assert np.median(veil_dn[inside]) > 300
    assert np.sqrt(np.mean(left_over[inside] ** 2)) < 0.03 * np.sqrt(np.mean(veil_dn[inside] ** 2))
    # a frame without veil (efficiency 1) is returned as it was
    assert np.array_equal(remove_veil(frame, ROIS, Veil(1.0, 160.0, 64.0)), frame)


def test_the_veil_is_measured_from_a_bright_square_on_black():
    rng = np.random.default_rng(5)
    truth = Veil(efficiency=0.70, diameter_px=150.0, black_level_dn=64.0)
    light = np.zeros(SHAPE, np.float32)
    for x, y, w, h in ROIS:
        cx, cy = x + w // 2, y + h // 2
        light[cy - 12:cy + 12, cx - 12:cx + 12] = 3000.0
    fit = measure_veil(_exposed(light, truth, rng), ROIS, factor=4)
    assert fit.veil.efficiency == pytest.approx(truth.efficiency, abs=0.01)
    assert fit.veil.diameter_px == pytest.approx(truth.diameter_px, rel=0.03)
    assert fit.veil.black_level_dn == pytest.approx(truth.black_level_dn, abs=1.0)


def test_a_frame_with_no_bright_target_is_refused():
    flat = np.full(SHAPE, 64, np.uint16)
    with pytest.raises(FrameError, match="no bright target"):
        measure_veil(flat, ROIS, factor=4)


def test_the_virtual_rig_s_veil_is_measured_as_designed():
    """One full-size capture of the rig's ``veil-target`` scene (the end-to-end case)."""
    from inspection.cameras import VirtualRig

    rig = VirtualRig("veil-target", seed=3)
    cal = rig.calibration
    fit = measure_veil(rig.capture().frame, (cal.left.roi, cal.right.roi))
    design = rig.design_veil()
    assert fit.veil.efficiency == pytest.approx(design["efficiency"], abs=0.005)
    assert fit.veil.diameter_px == pytest.approx(design["diameter_px"], rel=0.01)
    assert fit.veil.black_level_dn == pytest.approx(design["black_level_dn"], abs=1.0)
    assert veil_from_metadata(cal.metadata) == Veil(design["efficiency"],
                                                     design["diameter_px"],
                                                     design["black_level_dn"])


@pytest.mark.parametrize(("entry", "message"), [
    ([0.7], "metadata.veil must be an object"),
    ({"efficiency": 0.7, "diameter_px": 100}, r"metadata.veil.black_level_dn must be a number"),
    ({"efficiency": 0.3, "diameter_px": 100, "black_level_dn": 64},
     r"metadata.veil efficiency must be in \(0.5, 1\]"),
])
def test_a_malformed_veil_entry_names_the_key(entry, message):
    with pytest.raises(CalibrationError, match=message):
        veil_from_metadata({"veil": entry}, source="cal.json")
    assert veil_from_metadata({}) is None


def _with_veil(cal: Calibration, veil: Veil) -> Calibration:
    return replace(cal, metadata={**cal.metadata, "veil": veil.to_dict()})


def test_the_pipeline_takes_the_calibrated_veil_out_before_matching(scene):
    left, right, _ = scene
    cal = calibration()
    clean = raw_frame(left, right, cal).astype(np.float32)
    veil = Veil(efficiency=0.74, diameter_px=300.0, black_level_dn=0.0)
    spread = cv2.filter2D(clean, -1, disc(veil.diameter_px), borderType=cv2.BORDER_CONSTANT)
    veiled = np.rint(0.74 * clean + 0.26 * spread).astype(np.uint16)
    reference = run_pipeline(np.rint(0.74 * clean).astype(np.uint16), cal)
    removed = run_pipeline(veiled, _with_veil(cal, veil))
    kept = run_pipeline(veiled, _with_veil(cal, veil), PipelineOptions(veil=False))
    assert removed.summary()["veil"]["removed"] is True
    assert "veil" in removed.timings_s
    assert kept.summary()["veil"] == {"removed": False, "reason": "turned off (veil = false)",
                                      **veil.to_dict()}
    assert reference.summary()["veil"]["removed"] is False
    both = np.isfinite(reference.disparity) & np.isfinite(removed.disparity)
    assert both.mean() > 0.5
    assert np.median(np.abs(removed.disparity[both] - reference.disparity[both])) < 0.02


def test_ocfn_veil_writes_a_new_calibration_and_never_the_input(tmp_path, capsys):
    rng = np.random.default_rng(6)
    cal = calibration()
    width, height = cal.raw_size
    light = np.zeros((height, width), np.float32)
    for view in (cal.left, cal.right):
        x, y, w, h = view.roi
        light[y + h // 2 - 10:y + h // 2 + 10, x + w // 2 - 10:x + w // 2 + 10] = 3000.0
    truth = Veil(efficiency=0.8, diameter_px=120.0, black_level_dn=64.0)
    spread = cv2.filter2D(light, -1, disc(truth.diameter_px), borderType=cv2.BORDER_CONSTANT)
    frame = np.rint(64.0 + 0.8 * light + 0.2 * spread + rng.normal(0, 1.0, light.shape))
    cv2.imwrite(str(tmp_path / "target.png"), frame.astype(np.uint16))
    src = save_calibration(cal, tmp_path / "cal.json")
    before = src.read_bytes()
    out = tmp_path / "cal_veil.json"
    assert main(["veil", str(tmp_path / "target.png"), "--calib", str(src),
                 "--out", str(out)]) == 0
    assert "focusing efficiency" in capsys.readouterr().out
    written = load_calibration(out)
    measured = veil_from_metadata(written.metadata)
    assert measured is not None and measured.efficiency == pytest.approx(0.8, abs=0.02)
    assert written.metadata["veil"]["measured_from"] == "target.png"
    assert written.geometry_key() == cal.geometry_key()
    assert src.read_bytes() == before
    # the input itself, and an existing output without --overwrite, are refused
    assert main(["veil", str(tmp_path / "target.png"), "--calib", str(src),
                 "--out", str(src)]) == 2
    assert main(["veil", str(tmp_path / "target.png"), "--calib", str(src),
                 "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert json.loads(src.read_text()) == json.loads(before)
