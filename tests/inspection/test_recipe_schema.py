"""One recipe schema: what the run would refuse, parsing (and so --dry-run) refuses."""

from __future__ import annotations

from pathlib import Path

import pytest

from inspection.cameras import open_camera
from inspection.cli import main
from inspection.errors import CameraError, RecipeError
from inspection.recipe import parse_recipe
from inspection.recipe.camera import CAMERA_SPECS
from inspection.recipe.fields import declared
from inspection.recipe.options import parameter_tables
from inspection.recipe.specs import CaptureSpec, CardSpec, GridSpec, ShotSpec, StageSpec, SweepSpec

SHOT = """
name = "shot"
kind = "single_shot"
[rig]
calibration = "from-camera"
[rig.camera]
type = "virtual"
scene = "cards"
[ocfn]
depth_range_mm = [200.0, 340.0]
[shot]
frames = 1
"""


def _dry_run(tmp_path: Path, text: str, capsys) -> tuple[int, str, Path]:
    recipe = tmp_path / "r.toml"
    recipe.write_text(text, encoding="utf-8")
    code = main(["run", "--dry-run", str(recipe), "--out", str(tmp_path / "runs")])
    out = capsys.readouterr()
    assert not (tmp_path / "runs").exists()
    return code, out.err, recipe


def test_the_plain_shot_passes_the_dry_run(tmp_path, capsys):
    code, err, _ = _dry_run(tmp_path, SHOT, capsys)
    assert code == 0, err


def test_a_stereo_value_of_the_wrong_type_fails_the_dry_run(tmp_path, capsys):
    text = SHOT.replace("[shot]", "[ocfn.stereo]\nblock_size = \"big\"\n[shot]")
    code, err, recipe = _dry_run(tmp_path, text, capsys)
    assert code == 2
    assert f"{recipe}: ocfn.stereo.block_size: expected an integer, got str 'big'" in err


def test_a_stereo_value_the_matcher_refuses_fails_the_dry_run(tmp_path, capsys):
    text = SHOT.replace("[shot]", "[ocfn.stereo]\nblock_size = 4\n[shot]")
    code, err, recipe = _dry_run(tmp_path, text, capsys)
    assert code == 2
    assert f"{recipe}: ocfn.stereo.block_size: block_size must be odd and >= 1, got 4" in err


def test_a_misspelt_opencv_camera_key_fails_the_dry_run_with_a_suggestion(tmp_path, capsys):
    (tmp_path / "cal.json").write_text("{}")
    text = (SHOT.replace('"from-camera"', '"cal.json"')
            .replace('type = "virtual"\nscene = "cards"', 'type = "opencv"\nexposre_ms = 10'))
    code, err, recipe = _dry_run(tmp_path, text, capsys)
    assert code == 2
    assert (f"{recipe}: rig.camera.exposre_ms: unknown key (did you mean 'exposure_ms'? "
            f"expected one of: device, exposure_ms, gain, average, bit_depth, type)") in err
    assert "1 problem in the recipe" in err


def test_every_error_is_listed_once_with_its_location(tmp_path, capsys):
    text = (SHOT.replace("[shot]", "[ocfn.stereo]\nblock_size = \"big\"\nmode = \"fast\"\n"
                                   "[ocfn.refinement]\niteration = 2\n[shot]")
            .replace('scene = "cards"', 'scene = "cards"\nexposure_ms = -1\nseed = 1.5'))
    code, err, recipe = _dry_run(tmp_path, text, capsys)
    assert code == 2
    assert "5 problems in the recipe" in err
    for where in ("ocfn.stereo.block_size: expected an integer",
                  "ocfn.stereo.mode: mode must be one of ['3way', 'hh', 'hh4', 'sgbm'], got 'fast'",
                  "ocfn.refinement.iteration: unknown key (did you mean 'iterations'?",
                  "rig.camera.exposure_ms: -1 is out of range (expected > 0)",
                  "rig.camera.seed: expected an integer, got float 1.5"):
        assert f"{recipe}: {where}" in err, (where, err)


def test_mono_onnx_is_accepted_as_load_mono_accepts_it(tmp_path, monkeypatch):
    model = tmp_path / "depth.onnx"
    model.write_bytes(b"")
    monkeypatch.setenv("OCFN_MONO_MODEL", str(model))
    recipe = parse_recipe(SHOT.replace("depth_range_mm", "mono = \"onnx\"\ndepth_range_mm"),
                          source=tmp_path / "r.toml")
    assert recipe.options.mono == "onnx"
    text = SHOT.replace("depth_range_mm", f"mono = \"onnx:{model}\"\ndepth_range_mm")
    assert parse_recipe(text, source=tmp_path / "r.toml").options.mono == f"onnx:{model}"


def test_mono_onnx_without_a_model_is_refused(tmp_path, monkeypatch):
    monkeypatch.delenv("OCFN_MONO_MODEL", raising=False)
    text = SHOT.replace("depth_range_mm", "mono = \"onnx\"\ndepth_range_mm")
    with pytest.raises(RecipeError) as info:
        parse_recipe(text, source="r.toml")
    assert info.value.problems == ["r.toml: ocfn.mono: 'onnx' needs a model: give "
                                   "\"onnx:MODEL.onnx\" or set OCFN_MONO_MODEL to the path of "
                                   "an .onnx file"]
    missing = tmp_path / "absent.onnx"
    with pytest.raises(RecipeError, match="absent.onnx does not exist"):
        parse_recipe(text.replace('"onnx"', f'"onnx:{missing}"'), source="r.toml")


def test_the_pipeline_options_are_built_while_parsing():
    text = SHOT.replace("[shot]", "[ocfn.stereo]\nblock_size = 7\n[ocfn.verify]\n"
                                  "shifts_px = [3, 5]\n[shot]")
    options = parse_recipe(text.replace("[200.0, 340.0]", "\"auto\""), source="r.toml").options
    assert options.stereo.block_size == 7 and options.verify.shifts_px == (3, 5)
    assert options.depth_range_mm == "auto" and options.refinement.on_reject == "nan"
    with pytest.raises(RecipeError) as info:
        parse_recipe(text.replace("[3, 5]", "[0]"), source="r.toml")
    assert info.value.problems == ["r.toml: ocfn.verify.shifts_px: shifts_px must be positive "
                                   "whole pixels, got (0,)"]
    with pytest.raises(RecipeError, match="r.toml: ocfn.fusion: fusion must be one of"):
        parse_recipe(text.replace("[ocfn.stereo]", "[ocfn]\nfusion = \"magic\"\n[ocfn.stereo]")
                     .replace("[ocfn]\ndepth_range_mm", "[x]\ndepth_range_mm"), source="r.toml")


@pytest.mark.parametrize("cls", [StageSpec, GridSpec, SweepSpec, CardSpec, ShotSpec, CaptureSpec,
                                 *CAMERA_SPECS.values(), *parameter_tables().values()])
def test_every_declared_key_has_a_type_or_a_reader(cls):
    decls = declared(cls)
    assert decls and all(d.name for d in decls)
    custom = {"travel_mm", "box_px", "regions", "nominal_mm", "board", "device"}
    assert all(d.kind is not None or d.name in custom for d in decls), decls


def test_open_camera_checks_the_same_declaration():
    with pytest.raises(CameraError, match=r"exposre_ms: unknown key \(did you mean"):
        open_camera({"type": "opencv", "exposre_ms": 10})
    with pytest.raises(CameraError, match="average must be >= 1, got 0"):
        open_camera({"type": "opencv", "average": 0})


def test_the_real_run_refuses_the_same_recipe_before_any_run_folder(tmp_path, capsys):
    recipe = tmp_path / "r.toml"
    recipe.write_text(SHOT.replace("[shot]", "[ocfn.stereo]\nblock_size = \"big\"\n[shot]"))
    assert main(["run", str(recipe), "--out", str(tmp_path / "runs"), "--no-report"]) == 2
    assert f"{recipe}: ocfn.stereo.block_size: expected an integer" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()
