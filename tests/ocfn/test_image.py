"""One image normalisation: grey levels from the declared bit depth, never from the content."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from ocfn.errors import FrameError
from ocfn.image import (
    add_png_sbit,
    grey,
    matching_pair,
    normalise,
    png_significant_bits,
    resolve_bit_depth,
)
from ocfn.io import read_image
from ocfn.mono.base import as_grey_float
from ocfn.pipeline import PipelineOptions, run_pipeline
from tests.helpers.stereo_scene import calibration, raw_frame


def test_normalise_divides_by_the_declared_full_scale_and_saturates_above_it():
    frame = np.array([[0, 2048, 4095, 65535]], np.uint16)
    np.testing.assert_allclose(normalise(frame, 12), [[0, 2048 / 4095, 1, 1]], rtol=1e-6)
    np.testing.assert_allclose(normalise(frame), frame / 65535.0, rtol=1e-6)  # undeclared: 16
    np.testing.assert_allclose(normalise(np.array([[255]], np.uint8)), [[1.0]])
    assert normalise(np.array([[0.25, 1.5]], np.float32)).tolist() == [[0.25, 1.0]]
    # the scale of the other pixels does not depend on one bright pixel
    dim = np.full((4, 4), 1000, np.uint16)
    hot = dim.copy()
    hot[0, 0] = 65535
    assert np.array_equal(normalise(dim, 12)[1:], normalise(hot, 12)[1:])
    assert np.array_equal(as_grey_float(dim, 12)[1:], as_grey_float(hot, 12)[1:])


def test_bit_depth_precedence_and_validation():
    u16, u8 = np.zeros((2, 2), np.uint16), np.zeros((2, 2), np.uint8)
    assert resolve_bit_depth(u16) == 16 and resolve_bit_depth(u8) == 8
    assert resolve_bit_depth(u16, None, 12, 14) == 12
    assert resolve_bit_depth(np.zeros((2, 2), np.float32), 12) == 0
    with pytest.raises(FrameError, match="does not fit its 8-bit container"):
        resolve_bit_depth(u8, 12)
    with pytest.raises(FrameError, match="must be one of"):
        resolve_bit_depth(u16, 11)


def test_grey_conversion_rules():
    bgr = np.zeros((3, 4, 3), np.uint16)
    bgr[..., 2] = 1000  # red
    assert grey(bgr).dtype == np.uint16 and grey(bgr)[0, 0] == round(0.299 * 1000)
    assert grey(np.zeros((3, 4, 1), np.uint8)).shape == (3, 4)
    assert grey(np.zeros((3, 4), np.float64)).dtype == np.float32
    with pytest.raises(FrameError, match="NaN"):
        grey(np.full((3, 4), np.nan, np.float32))
    with pytest.raises(FrameError, match="2-D"):
        grey(np.zeros((3, 4, 2), np.uint8))
    with pytest.raises(FrameError, match="dtype"):
        grey(np.zeros((3, 4), np.int32))


def test_matching_pair_ignores_a_hot_pixel(rng):
    left = rng.integers(400, 3400, (120, 160)).astype(np.uint16)
    right = np.roll(left, -5, axis=1)
    hot = left.copy()
    hot[50, 60] = 65535
    a, b = matching_pair(left, right), matching_pair(hot, right)
    changed = a[0] != b[0]
    assert changed.sum() <= 1 and np.array_equal(a[1], b[1])


def test_png_sbit_round_trip(tmp_path):
    frame = np.arange(12, dtype=np.uint16).reshape(3, 4) * 300
    ok, data = cv2.imencode(".png", frame)
    path = tmp_path / "f.png"
    path.write_bytes(add_png_sbit(data.tobytes(), 12))
    assert png_significant_bits(path) == 12
    read = read_image(path)
    assert np.array_equal(read.image, frame) and read.bit_depth == 12 and not read.lossy
    plain = tmp_path / "p.png"
    plain.write_bytes(data.tobytes())
    assert png_significant_bits(plain) is None


def test_a_hot_pixel_changes_the_depth_less_than_the_sensor_noise_does(scene):
    left, right, truth = scene  # 12-bit data (400..3400) in uint16
    cal = replace(calibration(), metadata={"depth_range_mm": [200.0, 400.0], "bit_depth": 12})
    options = PipelineOptions(refine=False)
    clean = raw_frame(left, right, cal).astype(np.float64)

    def exposed(seed):
        noise = np.random.default_rng(seed).normal(0.0, 6.0, clean.shape)
        return np.clip(np.round(clean + noise), 0, 4095).astype(np.uint16)

    frame = exposed(1)
    hot = frame.copy()
    hot[cal.left.roi[1] + 70, cal.left.roi[0] + 120] = 65535  # one pixel above the 12 bits
    base = run_pipeline(frame, cal, options)
    with_hot = np.abs(run_pipeline(hot, cal, options).depth - base.depth)
    redrawn = np.abs(run_pipeline(exposed(2), cal, options).depth - base.depth)
    # the old rule (uint16 / 4095, or / 65535 once any value exceeds 4095) rescaled every grey
    # level 16x for the guided prior and moved the depth wherever the stereo has holes
    for q in (50, 99, 99.9):
        assert np.percentile(with_hot, q) <= np.percentile(redrawn, q), q
    assert np.mean(with_hot > 0.1) <= np.mean(redrawn > 0.1)
