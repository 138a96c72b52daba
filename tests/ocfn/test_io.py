"""Image and map I/O: 8/16-bit and colour frames, float32 TIFF, PFM with our own reader."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from ocfn.errors import FrameError
from ocfn.io import read_float_tiff, read_frame, read_pfm, to_grey, write_float_tiff, write_pfm

DATA = Path(os.environ.get("OCFN_SHARED_DIR", Path(__file__).parents[3] / "shared")) / "data"


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_read_frame_grey_and_colour(tmp_path, rng, dtype):
    top = np.iinfo(dtype).max
    grey = rng.integers(0, top, size=(30, 40), dtype=dtype)
    cv2.imwrite(str(tmp_path / "g.png"), grey)
    out = read_frame(tmp_path / "g.png")
    assert out.dtype == dtype and np.array_equal(out, grey)
    colour = np.dstack([grey, grey, grey])
    cv2.imwrite(str(tmp_path / "c.png"), colour)
    out = read_frame(tmp_path / "c.png")
    assert out.shape == (30, 40) and out.dtype == dtype
    assert np.abs(out.astype(int) - grey.astype(int)).max() <= 1
    cv2.imwrite(str(tmp_path / "c.tiff"), colour)
    assert read_frame(tmp_path / "c.tiff").shape == (30, 40)


def test_to_grey_rules():
    assert to_grey(np.zeros((4, 5, 1), np.uint8)).shape == (4, 5)
    assert to_grey(np.zeros((4, 5, 4), np.uint16)).shape == (4, 5)
    with pytest.raises(FrameError, match="8- or 16-bit"):
        to_grey(np.zeros((4, 5), np.float32))
    with pytest.raises(FrameError, match="shape"):
        to_grey(np.zeros((4, 5, 2), np.uint8))


def test_read_frame_errors(tmp_path):
    with pytest.raises(FrameError, match="no such image"):
        read_frame(tmp_path / "none.png")
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(FrameError, match="cannot decode"):
        read_frame(tmp_path / "junk.png")


def test_float_tiff_round_trip(tmp_path, rng):
    a = rng.normal(200, 5, size=(17, 23)).astype(np.float32)
    a[3, 4] = np.nan
    path = write_float_tiff(tmp_path / "d.tiff", a)
    b = read_float_tiff(path)
    assert b.dtype == np.float32 and np.array_equal(a, b, equal_nan=True)
    assert [p.name for p in tmp_path.iterdir()] == ["d.tiff"]
    with pytest.raises(ValueError, match="suffix"):
        write_float_tiff(tmp_path / "d.png", a)
    cv2.imwrite(str(tmp_path / "u8.tiff"), np.zeros((3, 3), np.uint8))
    with pytest.raises(FrameError, match="float32"):
        read_float_tiff(tmp_path / "u8.tiff")


def test_pfm_round_trip_and_orientation(tmp_path):
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    a[0, 1] = np.nan
    write_pfm(tmp_path / "d.pfm", a)
    raw = (tmp_path / "d.pfm").read_bytes()
    assert raw.startswith(b"Pf\n4 3\n-1.0\n")
    # bottom row first in the file
    assert np.frombuffer(raw[-16:], "<f4").tolist() == [0, np.inf, 2, 3]
    b = read_pfm(tmp_path / "d.pfm")
    assert np.isinf(b[0, 1])
    b[0, 1] = np.nan
    assert np.array_equal(a, b, equal_nan=True)


def test_pfm_big_endian_and_colour(tmp_path):
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    (tmp_path / "be.pfm").write_bytes(b"Pf\n3 2\n1.0\n" + a[::-1].astype(">f4").tobytes())
    assert np.array_equal(read_pfm(tmp_path / "be.pfm"), a)
    c = np.arange(18, dtype=np.float32).reshape(2, 3, 3)
    (tmp_path / "c.pfm").write_bytes(b"PF\n3 2\n-1\n" + c[::-1].astype("<f4").tobytes())
    assert np.array_equal(read_pfm(tmp_path / "c.pfm"), c)


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b"P5\n3 2\n255\n", "not a PFM"),
        (b"Pf\n3\n", "truncated PFM header"),
        (b"Pf\nx 2\n-1\n", "malformed"),
        (b"Pf\n3 2\n0\n", "malformed"),
        (b"Pf\n3 2\n-1\n" + b"\0" * 20, "truncated"),
    ],
)
def test_pfm_errors(tmp_path, payload, match):
    (tmp_path / "bad.pfm").write_bytes(payload)
    with pytest.raises(FrameError, match=match):
        read_pfm(tmp_path / "bad.pfm")


def test_pfm_missing(tmp_path):
    with pytest.raises(FrameError, match="cannot read"):
        read_pfm(tmp_path / "none.pfm")


@pytest.mark.skipif(not (DATA / "stereo").is_dir(), reason="shared Middlebury data not present")
def test_real_middlebury_pfm():
    gt = read_pfm(DATA / "stereo" / "mb2014Q-Adirondack" / "disp0GT.pfm")
    assert gt.shape == (496, 718)
    known = np.isfinite(gt)
    # the data README's numbers: 9.463 .. 63.045 px, 99.66 % known
    assert gt[known].min() == pytest.approx(9.463, abs=1e-3)
    assert gt[known].max() == pytest.approx(63.045, abs=1e-3)
    assert known.mean() * 100 == pytest.approx(99.66, abs=0.01)
    mask = cv2.imread(str(DATA / "stereo" / "mb2014Q-Adirondack" / "mask0nocc.png"), 0)
    assert np.array_equal(mask == 0, ~known)


def test_atomic_writes_get_ordinary_permissions(tmp_path):
    from ocfn import io

    target = io.write_bytes_atomic(tmp_path / "report.bin", b"x")
    assert target.stat().st_mode & 0o777 == 0o666 & ~io._UMASK
    assert [p.name for p in tmp_path.iterdir()] == ["report.bin"]
