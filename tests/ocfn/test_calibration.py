"""Calibration: the JSON contract, validation messages, atomic save, splitting a raw frame."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from ocfn.calibration import (
    FORMAT,
    Calibration,
    ViewCalibration,
    load_calibration,
    save_calibration,
    split_views,
)
from ocfn.errors import CalibrationError, FrameError


def make_dict() -> dict:
    K = [[4166.7, 0.0, 600.0], [0.0, 4166.7, 600.0], [0.0, 0.0, 1.0]]
    return {
        "format": FORMAT,
        "raw_size": [3072, 1300],
        "pixel_pitch_mm": 0.0024,
        "left": {"roi": [100, 50, 1200, 1200], "K": K, "dist": [0.01, 0, 0, 0, 0]},
        "right": {"roi": [1700, 50, 1200, 1200], "K": K, "dist": [0, 0, 0, 0, 0]},
        "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "T": [-4.0, 0.0, 0.0],
        "metadata": {"depth_range_mm": [150, 400], "serial": "A1"},
    }


def test_round_trip_preserves_everything(tmp_path):
    d = make_dict()
    d["vendor_note"] = {"x": 1}
    d["left"]["sensor_id"] = "L"
    cal = Calibration.from_dict(d, source="mem")
    assert cal.raw_size == (3072, 1300)
    assert cal.left.roi == (100, 50, 1200, 1200)
    assert cal.left.K.shape == (3, 3) and cal.left.K.dtype == np.float64
    assert cal.baseline_mm == pytest.approx(4.0)
    assert cal.metadata["serial"] == "A1"
    assert cal.to_dict() == json.loads(json.dumps(d))
    path = save_calibration(cal, tmp_path / "cal.json")
    assert load_calibration(path) == cal
    assert [p.name for p in tmp_path.iterdir()] == ["cal.json"]  # no temporary left behind


def test_frozen_and_read_only():
    cal = Calibration.from_dict(make_dict())
    with pytest.raises(AttributeError):
        cal.raw_size = (1, 1)
    with pytest.raises(ValueError):
        cal.left.K[0, 0] = 1.0
    cal.to_dict()["metadata"]["serial"] = "changed"
    assert cal.metadata["serial"] == "A1"


def test_equality_and_geometry_key():
    a = Calibration.from_dict(make_dict())
    d = make_dict()
    d["metadata"]["serial"] = "B2"
    b = Calibration.from_dict(d)
    assert a != b
    assert a.geometry_key() == b.geometry_key() and hash(a) == hash(b)
    d["T"] = [-4.1, 0, 0]
    assert Calibration.from_dict(d).geometry_key() != a.geometry_key()


def test_metadata_is_optional():
    d = make_dict()
    del d["metadata"]
    cal = Calibration.from_dict(d)
    assert cal.metadata == {}
    assert "metadata" not in cal.to_dict()


def test_direct_construction_is_validated():
    K = np.array([[100.0, 0, 10], [0, 100, 10], [0, 0, 1]])
    view = ViewCalibration(roi=(0, 0, 20, 20), K=K, dist=np.zeros(5))
    cal = Calibration(raw_size=(40, 20), pixel_pitch_mm=0.0024, left=view,
                      right=ViewCalibration(roi=(20, 0, 20, 20), K=K, dist=np.zeros(5)),
                      R=np.eye(3), T=np.array([-4.0, 0, 0]))
    assert Calibration.from_dict(cal.to_dict()) == cal
    with pytest.raises(CalibrationError, match="view.K"):
        ViewCalibration(roi=(0, 0, 20, 20), K=np.eye(2), dist=np.zeros(5))


def _mutated(path: tuple, value):
    d = make_dict()
    target = d
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return d


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("format",), KeyError, "'format': missing"),
        (("format",), "ocfn-calibration/2", "'format': must be"),
        (("raw_size",), KeyError, "'raw_size': missing"),
        (("raw_size",), [3072], "'raw_size': must be a list of 2"),
        (("raw_size",), [3072.5, 1300], "'raw_size'"),
        (("raw_size",), [0, 1300], "'raw_size': width and height"),
        (("pixel_pitch_mm",), -1, "'pixel_pitch_mm': must be finite and > 0"),
        (("pixel_pitch_mm",), "0.0024", "'pixel_pitch_mm': must be a number"),
        (("left",), KeyError, "'left': missing"),
        (("left",), [1, 2], "'left': must be an object"),
        (("left", "K"), KeyError, "'left.K': missing"),
        (("left", "K"), [[1, 0], [0, 1]], "'left.K': must have shape \\[3, 3\\]"),
        (("left", "K"), [[1, 0, 0], [0, 1, 0], [0, 0, float("nan")]], "'left.K': every entry "
                                                                       "must be finite"),
        (("left", "K"), [[100, 0, 0], [1, 100, 0], [0, 0, 1]], "'left.K': must be upper-tri"),
        (("right", "K"), [[-100, 0, 0], [0, 100, 0], [0, 0, 1]], "'right.K': focal lengths"),
        (("left", "K"), [[100, 0, "a"], [0, 100, 0], [0, 0, 1]], "'left.K': every entry must "
                                                                  "be a number"),
        (("left", "dist"), [0, 0, 0, 0], "'left.dist': must have shape \\[5\\]"),
        (("left", "dist"), [0, 0, float("inf"), 0, 0], "'left.dist': every entry must be fin"),
        (("right", "roi"), [1700, 50, 1400, 1200], "'right.roi'.*outside raw_size"),
        (("left", "roi"), [-1, 50, 1200, 1200], "'left.roi': x and y must be >= 0"),
        (("left", "roi"), [0, 200, 1200, 1200], "'left.roi'.*outside raw_size"),
        (("R",), [[1, 0, 0], [0, 1, 0]], "'R': must have shape"),
        (("R",), [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]], "'R': must be a rotation"),
        (("R",), [[-1, 0, 0], [0, 1, 0], [0, 0, 1]], "'R': must be a rotation"),
        (("T",), [0, 0, 0], "'T': baseline must be non-zero"),
        (("T",), [-4, 0], "'T': must have shape \\[3\\]"),
        (("metadata",), [1], "'metadata': must be an object"),
    ],
)
def test_validation_names_the_key(path, value, match):
    with pytest.raises(CalibrationError, match=match):
        Calibration.from_dict(_mutated(path, value), source="cal.json")


def test_error_names_the_source():
    with pytest.raises(CalibrationError, match=r"^cal\.json: calibration key 'T'"):
        Calibration.from_dict(_mutated(("T",), KeyError), source="cal.json")


def test_not_an_object():
    with pytest.raises(CalibrationError, match="must be a JSON object"):
        Calibration.from_dict([1, 2, 3])


def test_load_errors(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "ocfn-calibration/1",\n "raw_size": [1, 2,]}')
    with pytest.raises(CalibrationError, match="not valid JSON at line 2"):
        load_calibration(bad)
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps(_mutated(("left", "dist"), [0])))
    with pytest.raises(CalibrationError, match=f"{wrong.name}: calibration key 'left.dist'"):
        load_calibration(wrong)


def test_save_is_atomic_on_failure(tmp_path, monkeypatch):
    cal = Calibration.from_dict(make_dict())
    target = tmp_path / "cal.json"
    target.write_text("old")

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("ocfn.calibration.os.replace", boom)
    with pytest.raises(OSError, match="disk full"):
        save_calibration(cal, target)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["cal.json"]


def test_split_views():
    cal = Calibration.from_dict(make_dict())
    frame = np.arange(1300 * 3072, dtype=np.uint32).reshape(1300, 3072).astype(np.uint16)
    left, right = split_views(frame, cal)
    assert left.shape == right.shape == (1200, 1200)
    assert left[0, 0] == frame[50, 100] and right[-1, -1] == frame[1249, 2899]
    colour = np.zeros((1300, 3072, 3), np.uint8)
    assert split_views(colour, cal)[0].shape == (1200, 1200, 3)


def test_split_views_wrong_size_names_both_sizes():
    cal = Calibration.from_dict(make_dict())
    with pytest.raises(FrameError, match="1300x3072 px .* raw_size is 3072x1300 px"):
        split_views(np.zeros((3072, 1300), np.uint8), cal)
    with pytest.raises(FrameError, match="2-D"):
        split_views(np.zeros(10, np.uint8), cal)


def test_deepcopy_input_not_aliased():
    d = make_dict()
    cal = Calibration.from_dict(d)
    d["metadata"]["serial"] = "mutated"
    d["left"]["K"][0][0] = 1.0
    assert cal.metadata["serial"] == "A1" and cal.left.K[0, 0] == pytest.approx(4166.7)
    assert copy.deepcopy(cal) == cal
