"""The run folder: layout, atomic writes, the journal, resuming."""

from __future__ import annotations

import json
from datetime import UTC, datetime

import numpy as np
import pytest

from inspection.errors import RunError
from inspection.store import RunStore, atomic_write_bytes, read_float, read_frame


def _create(tmp_path, **kw):
    return RunStore.create(tmp_path / "runs", name="mini", kind="stage_sweep",
                           recipe_text='name = "mini"\n', calibration={"format": "x"},
                           stage={"url": "sim://"}, camera={"type": "virtual"},
                           started=datetime(2026, 12, 12, 13, 5, 1, tzinfo=UTC), **kw)


def test_create_layout_and_manifest(tmp_path):
    store = _create(tmp_path, operator="J. Doe")
    assert store.root.name == "20261212T130501Z_mini"
    for name in ("recipe.toml", "calibration.json", "manifest.json"):
        assert (store.root / name).is_file()
    assert (store.root / "frames").is_dir() and (store.root / "depth").is_dir()
    manifest = json.loads((store.root / "manifest.json").read_text())
    assert manifest["format"] == "ocfn-run/1" and manifest["status"] == "running"
    assert manifest["run_id"] == "20261212T130501Z_mini" and manifest["operator"] == "J. Doe"
    assert len(manifest["recipe"]["sha256"]) == 64 and manifest["steps"] == []
    second = _create(tmp_path)
    assert second.root.name == "20261212T130501Z_mini-2"


def test_frames_and_depth_round_trip(tmp_path, rng):
    store = _create(tmp_path)
    frame = rng.integers(0, 4096, size=(13, 29), dtype=np.uint16)
    rel = store.write_frame(3, 1, frame)
    assert rel == "frames/step0003_f01.png"
    back = read_frame(store.root / rel)
    assert back.dtype == np.uint16 and np.array_equal(back, frame)
    depth = rng.normal(212.5, 0.01, size=(7, 5)).astype(np.float32)
    depth[2, 3] = np.nan
    store.write_float("depth/step0003.tiff", depth)
    again = read_float(store.root / "depth/step0003.tiff")
    assert again.dtype == np.float32
    assert np.array_equal(np.isnan(again), np.isnan(depth))
    assert np.array_equal(again[~np.isnan(again)], depth[~np.isnan(depth)])
    with pytest.raises(RunError, match="uint8 or uint16"):
        store.write_frame(0, 0, depth)


def test_journal_and_reopen(tmp_path):
    store = _create(tmp_path)
    store.journal({"index": 1, "commanded_mm": 5.03})
    store.journal({"index": 0, "commanded_mm": 5.0})
    store.journal({"index": 1, "commanded_mm": 5.03, "again": True})
    assert store.completed_steps == {0, 1}
    reopened = RunStore.open(store.root)
    assert [s["index"] for s in reopened.manifest["steps"]] == [0, 1]
    assert reopened.manifest["steps"][1]["again"] is True
    reopened.set_status("interrupted", "stopped")
    assert json.loads((store.root / "manifest.json").read_text())["status"] == "interrupted"
    reopened.mark_resumed()
    assert reopened.status == "running" and len(reopened.manifest["resumed_utc"]) == 1
    with pytest.raises(ValueError, match="status"):
        reopened.set_status("paused")


def test_open_refuses_a_changed_recipe_or_no_run(tmp_path):
    store = _create(tmp_path)
    (store.root / "recipe.toml").write_text('name = "other"\n')
    with pytest.raises(RunError, match="changed since the run started"):
        RunStore.open(store.root)
    with pytest.raises(RunError, match="not a run folder"):
        RunStore.open(tmp_path)


def test_atomic_write_leaves_no_partial_file(tmp_path):
    target = tmp_path / "a.bin"
    atomic_write_bytes(target, b"old")


    with pytest.raises(TypeError):
        atomic_write_bytes(target, object())  # fails while writing
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_nan_becomes_null_in_json(tmp_path):
    store = _create(tmp_path)
    store.write_json("analysis.json", {"x": float("nan"), "y": np.float32(1.5),
                                       "z": np.arange(2)})
    assert json.loads((store.root / "analysis.json").read_text()) == {"x": None, "y": 1.5,
                                                                      "z": [0, 1]}


def test_results_written_as_csv_and_parquet(tmp_path):
    import pandas as pd

    store = _create(tmp_path)
    table = pd.DataFrame({"step": [0, 0], "region": ["r0c0", "r0c1"], "depth_mm": [1.0, 2.0]})
    written = store.write_results(table)
    assert "results.csv" in written
    pd.testing.assert_frame_equal(pd.read_csv(store.root / "results.csv"), table,
                                  check_dtype=False)
    pytest.importorskip("pyarrow")
    assert pd.read_parquet(store.root / "results.parquet").equals(table)
