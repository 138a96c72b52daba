"""Real captures not rendered here: OpenCV's 13-pair stereo sample against OpenCV's own pipeline."""

from __future__ import annotations

import cv2
import pytest


def test_opencv_stereo_sample_matches_the_reference_pipeline(opencv_sample):
    """Real captures not rendered here: OpenCV's 13-pair sample (Debian's opencv-doc package,
    extracted by scripts/setup). RMS within 1.1x of OpenCV's reference pipeline, baseline and
    focal lengths within 1 %."""
    bench, folder = opencv_sample
    files = bench.pairs(folder)
    images = [(cv2.imread(str(a), cv2.IMREAD_GRAYSCALE), cv2.imread(str(b), cv2.IMREAD_GRAYSCALE))
              for a, b in files]
    ref = bench.reference(images)
    got, fit = bench.ours(images, [a.name for a, _ in files])
    assert got["pairs"] == ref["pairs"] == 13 and fit.failed == []
    assert got["rms_px"] <= 1.1 * ref["rms_px"]
    for key in ("baseline", "left_fx", "left_fy", "right_fx", "right_fy"):
        assert got[key] == pytest.approx(ref[key], rel=0.01), key
    # JPEG frames: the compression took the sensor noise out of the flat squares, so no
    # repeatability is claimed from them (the stated uncertainties stand)
    u = fit.calibration.metadata["uncertainty"]
    assert u["sensor_noise"]["measured"] is False and "lossy" in u["sensor_noise"]["reason"]
    assert u["baseline_mm"] > 0


def test_opencv_stereo_sample_swapped_pairs_are_dropped_and_named(opencv_sample):
    """Two left images swapped (a pairing slip): both frames named, the rest calibrates."""
    bench, folder = opencv_sample
    files = bench.pairs(folder)
    files[2], files[3] = (files[3][0], files[2][1]), (files[2][0], files[3][1])
    images = [(cv2.imread(str(a), cv2.IMREAD_GRAYSCALE), cv2.imread(str(b), cv2.IMREAD_GRAYSCALE))
              for a, b in files]
    names = [f"{a.name}+{b.name}" for a, b in files]
    got, fit = bench.ours(images, names)
    reasons = {f["name"]: f["reason"] for f in fit.failed}
    assert sorted(reasons) == sorted(names[2:4])
    assert all("mismatched" in r for r in reasons.values())
    assert got["pairs"] == 11 and got["rms_px"] < 0.3
