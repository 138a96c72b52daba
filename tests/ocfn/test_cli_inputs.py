"""``ocfn depth`` on inputs as other cameras give them: JPEG, calib.txt, minimal calibrations."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from inspection.cameras.folder import FolderCamera
from inspection.cli import main
from ocfn.calibration import save_calibration
from ocfn.errors import CalibrationError
from ocfn.io import read_float_tiff
from ocfn.rectified_calib import load_any_calibration
from tests.helpers.stereo_scene import B_MM, F_PX, HEIGHT, WIDTH, calibration, raw_frame


def _run(*argv):
    return main(["depth", *map(str, argv)])


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def _inner_median_error(out, truth):
    depth = read_float_tiff(out / "depth.tiff")
    return float(np.median(np.abs(depth - truth)[10:-10, 60:-10]))


CALIB_TXT = f"""cam0=[{F_PX} 0 {WIDTH / 2}; 0 {F_PX} {HEIGHT / 2}; 0 0 1]
cam1=[{F_PX} 0 {WIDTH / 2}; 0 {F_PX} {HEIGHT / 2}; 0 0 1]
doffs=0
baseline={B_MM}
width={WIDTH}
height={HEIGHT}
ndisp=64
isint=0
vmin=30
vmax=42
"""


def test_a_jpeg_frame_is_read_with_a_warning(scene, tmp_path, capsys):
    left, right, truth = scene
    cal = calibration()
    save_calibration(cal, tmp_path / "calibration.json")
    frame8 = (raw_frame(left, right, cal) // 16).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "frame.jpg"), frame8, [cv2.IMWRITE_JPEG_QUALITY, 95])
    out = tmp_path / "out"
    assert _run(tmp_path / "frame.jpg", "--calib", tmp_path / "calibration.json",
                "--out", out) == 0
    err = capsys.readouterr().err
    assert "frame.jpg is a JPEG: lossy compression" in err
    summary = _summary(out)
    assert any("lossy compression" in w for w in summary["warnings"])
    assert _inner_median_error(out, truth) < 1.0
    # the same rules for a folder: JPEG frames are replayed, with the warning in the metadata
    (tmp_path / "frames").mkdir()
    cv2.imwrite(str(tmp_path / "frames" / "a.JPG"), frame8)
    (tmp_path / "frames" / "notes.txt").write_text("not a frame")
    with FolderCamera(tmp_path / "frames") as camera:
        assert [p.name for p in camera.files] == ["a.JPG"]
        capture = camera.capture()
    assert "lossy compression" in capture.metadata["lossy_compression"]
    # and a file type neither reads is refused by name
    (tmp_path / "frame.bmp").write_bytes(b"BM")
    assert _run(tmp_path / "frame.bmp", "--calib", tmp_path / "calibration.json",
                "--out", tmp_path / "bmp") == 2
    assert "not a frame file" in capsys.readouterr().err


def test_a_middlebury_calib_txt_pair_without_a_depth_range(scene, tmp_path, capsys):
    left, right, truth = scene
    cv2.imwrite(str(tmp_path / "im0.png"), left)
    cv2.imwrite(str(tmp_path / "im1.png"), right)
    (tmp_path / "calib.txt").write_text(CALIB_TXT)
    out = tmp_path / "out"
    assert _run("--left", tmp_path / "im0.png", "--right", tmp_path / "im1.png",
                "--calib", tmp_path / "calib.txt", "--out", out, "--no-refine") == 0
    summary = _summary(out)
    rng = summary["depth_range"]
    assert rng["source"] == "auto" and rng["allowed_px"] == [0.0, 64.0]
    low, high = rng["disparity_band_px"]
    assert low <= F_PX * B_MM / 300.0 and high >= F_PX * B_MM / 240.0  # 32 and 40 px
    near, far = summary["depth_range_mm"]
    assert near <= 240.0 and (far is None or far >= 300.0)  # None: the far end is infinity
    assert summary["depth_is_metric"] is True and summary["warnings"] == []
    assert _inner_median_error(out, truth) < 1.0
    assert "depth range (auto)" in capsys.readouterr().out


def test_a_minimal_rectified_calibration(scene, tmp_path):
    left, right, truth = scene
    cv2.imwrite(str(tmp_path / "l.png"), left)
    cv2.imwrite(str(tmp_path / "r.png"), right)
    minimal = {"format": "ocfn-rectified/1", "fx_px": F_PX, "cx_left_px": WIDTH / 2,
               "cx_right_px": WIDTH / 2, "cy_px": HEIGHT / 2, "baseline_mm": B_MM}
    (tmp_path / "rect.json").write_text(json.dumps(minimal))
    out = tmp_path / "out"
    assert _run("--left", tmp_path / "l.png", "--right", tmp_path / "r.png",
                "--calib", tmp_path / "rect.json", "--out", out, "--no-refine") == 0
    assert _summary(out)["depth_range"]["source"] == "auto"
    assert _inner_median_error(out, truth) < 1.0
    del minimal["cy_px"]
    (tmp_path / "bad.json").write_text(json.dumps(minimal))
    with pytest.raises(CalibrationError, match="'cy_px' missing"):
        load_any_calibration(tmp_path / "bad.json", size_px=(WIDTH, HEIGHT))


def test_calib_txt_errors_name_the_file_and_key(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text(CALIB_TXT.replace(f"baseline={B_MM}\n", ""))
    with pytest.raises(CalibrationError, match=r"calib.txt: Middlebury calibration key 'baseline'"):
        load_any_calibration(path)
    path.write_text(CALIB_TXT.replace("cam1=[", "cam1=[1 2 "))
    with pytest.raises(CalibrationError, match="'cam1' must be a 3x3"):
        load_any_calibration(path)
    path.write_text("hello")
    with pytest.raises(CalibrationError, match="not a calibration"):
        load_any_calibration(path)
    cal = load_any_calibration_from_text(tmp_path, CALIB_TXT)
    assert cal.metadata["disparity_limits_px"] == [0.0, 64.0]
    assert cal.metadata["middlebury"]["vmin"] == "30"


def load_any_calibration_from_text(folder, text):
    path = folder / "c.txt"
    path.write_text(text)
    return load_any_calibration(path)


def test_strict_refuses_invented_depth_and_writes_nothing(scene, tmp_path, capsys):
    left, right, _ = scene
    thin_l = np.full_like(left, 1500)
    thin_r = np.full_like(right, 1500)
    thin_l[60:72, 100:112] = left[60:72, 100:112]
    thin_r[60:72, 60:72] = left[60:72, 100:112]
    cv2.imwrite(str(tmp_path / "l.png"), thin_l)
    cv2.imwrite(str(tmp_path / "r.png"), thin_r)
    save_calibration(calibration(), tmp_path / "calibration.json")
    args = ["--left", tmp_path / "l.png", "--right", tmp_path / "r.png",
            "--calib", tmp_path / "calibration.json", "--no-refine"]
    assert _run(*args, "--out", tmp_path / "strict", "--strict") == 9
    err = capsys.readouterr().err
    assert "thin stereo support" in err and "--strict: nothing written" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibration.json", "l.png", "r.png"]
    assert _run(*args, "--out", tmp_path / "loose") == 0
    assert "warning: thin stereo support" in capsys.readouterr().err
    summary = _summary(tmp_path / "loose")
    assert summary["depth_is_metric"] is False and summary["checks"]["support"] is False
    assert any("thin stereo support" in w for w in summary["warnings"])


def test_help_states_each_default(capsys):
    with pytest.raises(SystemExit):
        main(["depth", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "side by side, where the calibration's left.roi and right.roi say (default layout)" \
        in text
    assert "else auto: a coarse pass" in text
    assert "guided (default" in text and "default robust" in text
    assert "Middlebury calib.txt" in text and "JPEG" in text


def test_input_errors_name_the_file_once_and_what_was_expected(scene, tmp_path, capsys):
    left, right, _ = scene
    cal = calibration()
    save_calibration(cal, tmp_path / "calib.json")
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), left)
    image = tmp_path / "view.png"
    cv2.imwrite(str(image), left)
    out = tmp_path / "out"

    assert _run(small, "--calib", tmp_path / "calib.json", "--out", out) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ocfn depth: error: {small}: raw frame is {WIDTH}x{HEIGHT} px")
    assert f"(calibration {tmp_path / 'calib.json'})" in err

    missing = tmp_path / "nope.txt"
    assert _run("--left", image, "--right", image, "--calib", missing, "--out", out) == 2
    err = capsys.readouterr().err
    assert err.strip() == (f"ocfn depth: error: {missing}: cannot read the calibration file "
                           f"(No such file or directory)")
    assert _run("--left", image, "--right", image, "--calib", image, "--out", out) == 2
    assert "not UTF-8 text: expected an ocfn calibration JSON" in capsys.readouterr().err
    assert not out.exists()


def test_a_negative_min_region_is_refused_naming_the_option(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        _run("f.png", "--calib", "c.json", "--out", tmp_path / "o", "--min-region-px", "-3")
    assert exc.value.code == 2
    assert "argument --min-region-px: expected a number of px >= 0, got '-3'" in \
        capsys.readouterr().err
