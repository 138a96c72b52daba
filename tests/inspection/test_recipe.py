"""Recipe parsing and validation: every problem reported at once, with file and key."""

from __future__ import annotations

import pytest

from inspection.errors import RecipeError
from inspection.recipe import CardSpec, SweepSpec, load_recipe, parse_recipe
from tests.helpers.files import ROOT
from tests.helpers.recipes import make_recipe

SWEEP = make_recipe(rig={"calibration": "from-camera", "camera": {"seed": 3}},
                    acceptance={"slope": {"within": [0.98, 1.02]},
                                "residual_rms_um": {"max": 3.0, "unit": "µm"}})


def test_bundled_recipes_parse():
    names = {p.stem: load_recipe(p) for p in sorted((ROOT / "recipes").glob("*.toml"))}
    assert {"resolution-30um", "resolution-10um", "card-depth", "textureless-paper",
            "calibrate"} <= set(names)
    sweep = names["resolution-30um"].protocol
    assert isinstance(sweep, SweepSpec) and sweep.count == 34 and sweep.step_um == 30.0
    positions = sweep.positions_mm()
    assert positions[-1] - positions[0] == pytest.approx(0.990)
    cards = names["card-depth"].protocol
    assert isinstance(cards, CardSpec)
    assert [label for label, _ in cards.nominal_mm] == ["8", "9", "10", "J", "Q", "K"]
    assert [d for _, d in cards.nominal_mm] == [220.0, 230.0, 240.0, 250.0, 260.0, 270.0]


def test_sweep_recipe_values():
    recipe = parse_recipe(SWEEP, source="mini.toml")
    assert recipe.name == "mini" and recipe.kind == "stage_sweep"
    assert recipe.rig.stage.url == "sim://" and recipe.rig.stage.actuator == "Z925"
    assert recipe.camera_seed() == 3
    assert recipe.protocol.regions.rows == 4 and recipe.protocol.regions.box_px is None
    slope, rms = recipe.acceptance
    assert slope.comparison == "within" and slope.limit == (0.98, 1.02)
    assert rms.comparison == "<=" and rms.limit == 3.0 and rms.unit == "um"


def test_malformed_recipe_reports_every_problem():
    text = """
name = "bad name"
kind = "stage_sweep"
colour = "red"
[rig]
calibration = "missing.json"
[rig.camera]
type = "webcam"
[sweep]
start_mm = -1.0
step_um = "thirty"
count = 1
frames_per_step = 0
[sweep.regions]
box_px = [0, 0, -5]
[acceptance]
slope = { max = 1.0, unit = "mm" }
speed = { max = 1.0 }
"""
    with pytest.raises(RecipeError) as info:
        parse_recipe(text, source="bad.toml")
    problems = info.value.problems
    keys = [p.split(": ")[1] for p in problems]
    for key in ("name", "colour", "rig.calibration", "rig.camera.type", "sweep.start_mm",
                "sweep.step_um", "sweep.count", "sweep.frames_per_step", "sweep.regions.box_px",
                "acceptance.slope.unit", "acceptance.speed", "rig.stage"):
        assert key in keys, (key, problems)
    assert all(p.startswith("bad.toml: ") for p in problems)
    assert "12 problems" in str(info.value) or f"{len(problems)} problems" in str(info.value)


@pytest.mark.parametrize(
    ("change", "key", "words"),
    [
        (("count = 4", "count = 4.5"), "sweep.count", "expected an integer"),
        (("step_um = 30.0", "step_um = 0.1"), "sweep.step_um", "0.2 um minimum"),
        (("step_um = 30.0", ""), "sweep.step_um", "missing"),
        (('url = "sim://"', 'url = 5'), "rig.stage.url", "expected a string"),
        (('kind = "stage_sweep"', 'kind = "sweep"'), "kind", "not one of"),
        (("slope = { within = [0.98, 1.02] }", "slope = { within = [1.02, 0.98] }"),
         "acceptance.slope.within", "low <= high"),
        (("slope = { within = [0.98, 1.02] }", "slope = { max = 1, min = 0 }"),
         "acceptance.slope", "exactly one of"),
        (("[sweep]", "[sweep]\nsettle_s = true"), "sweep.settle_s", "expected a number"),
        (("[sweep]", "[ocfn]\ndepth_range_mm = [250, 180]\n[sweep]"), "ocfn.depth_range_mm",
         "min < max"),
        (("[sweep]", "[ocfn]\nmono = \"magic\"\n[sweep]"), "ocfn.mono", "guided"),
        (("[sweep]", "[cards]\ntolerance_pct = 1\n[sweep]"), "cards", "card_depth"),
        (("[sweep]", "[sweep.regions]\nrows = 1\ncols = 1\n[sweep]"), "sweep.regions",
         "at least 2 regions"),
    ],
)
def test_each_validation_branch(change, key, words):
    old, new = change
    assert old in SWEEP
    with pytest.raises(RecipeError) as info:
        parse_recipe(SWEEP.replace(old, new, 1), source="r.toml")
    match = [p for p in info.value.problems if p.split(": ")[1] == key]
    assert match and words in match[0], info.value.problems


def test_not_toml_and_missing_file(tmp_path):
    with pytest.raises(RecipeError, match="not valid TOML"):
        parse_recipe("name = ", source="x.toml")
    with pytest.raises(RecipeError, match="cannot read"):
        load_recipe(tmp_path / "absent.toml")


def test_card_recipe_regions_must_name_cards():
    text = """
name = "cards"
kind = "card_depth"
[rig.camera]
type = "virtual"
scene = "cards"
[cards]
nominal_mm = { "8" = 220.0, "9" = 230.0 }
[cards.regions]
"8" = [10, 10, 50, 50]
"7" = [100, 10, 50, 50]
"""
    with pytest.raises(RecipeError) as info:
        parse_recipe(text, source="c.toml")
    assert any("cards.regions.7" in p and "names no card" in p for p in info.value.problems)


def test_from_camera_needs_virtual_camera():
    text = SWEEP.replace('type = "virtual"\nscene = "resolution-target"\nseed = 3',
                         'type = "opencv"\ndevice = 0')
    with pytest.raises(RecipeError) as info:
        parse_recipe(text, source="r.toml")
    assert any("rig.calibration" in p and "from-camera" in p for p in info.value.problems)


def test_calibration_path_resolves_against_the_recipe(tmp_path):
    (tmp_path / "cal.json").write_text("{}")
    recipe = parse_recipe(SWEEP.replace('"from-camera"', '"cal.json"'),
                          source=tmp_path / "r.toml")
    assert recipe.rig.calibration == (tmp_path / "cal.json").resolve()


def test_nested_pipeline_tables_are_checked_and_applied():
    text = SWEEP.replace("[sweep]", "[ocfn.refinement]\non_reject = \"nan\"\niterations = 3\n"
                                    "[sweep]")
    options = parse_recipe(text, source="r.toml").options
    assert options.refinement.on_reject == "nan" and options.refinement.iterations == 3
    with pytest.raises(RecipeError) as info:
        parse_recipe(text.replace("iterations = 3", "iteration = 3"), source="r.toml")
    assert any(p.startswith("r.toml: ocfn.refinement.iteration: unknown key")
               for p in info.value.problems)
    with pytest.raises(RecipeError, match="ocfn.refinement"):
        parse_recipe(text.replace("iterations = 3", "iterations = 0"), source="r.toml")


def test_a_misspelt_kind_is_one_problem_with_the_closest_kind():
    text = make_recipe(kind="stage_swep", acceptance={"slope": {"within": [0.98, 1.02]}})
    with pytest.raises(RecipeError) as exc:
        parse_recipe(text, source="r.toml", check_paths=False)
    assert exc.value.problems == [
        "r.toml: kind: 'stage_swep' is not one of: stage_sweep, card_depth, single_shot, "
        "calibration_capture (did you mean 'stage_sweep'?)"]


@pytest.mark.parametrize("stage, problem", [
    ({"url": 5}, "r.toml: rig.stage.url: expected a string, got int 5"),
    ({"url": None, "actuator": "Z925"}, "r.toml: rig.stage.url: missing (expected a string)"),
    (None, "r.toml: rig.stage: a stage_sweep needs a [rig.stage] table with a url"),
])
def test_a_sweep_stage_problem_is_reported_once(stage, problem):
    with pytest.raises(RecipeError) as exc:
        parse_recipe(make_recipe(rig={"stage": stage}), source="r.toml", check_paths=False)
    assert exc.value.problems == [problem]


def test_an_option_the_pipeline_refuses_is_reported_with_the_other_problems():
    text = make_recipe(ocfn={"mono": "guidd", "fusion": "robst"})
    with pytest.raises(RecipeError) as exc:
        parse_recipe(text, source="r.toml", check_paths=False)
    assert exc.value.problems == [
        "r.toml: ocfn.mono: 'guidd' is not one of: guided, none, onnx, onnx:MODEL.onnx",
        "r.toml: ocfn.fusion: fusion must be one of paper, inverse, robust, got 'robst'"]


def test_an_unknown_actuator_is_a_recipe_problem_and_any_case_is_accepted():
    with pytest.raises(RecipeError) as exc:
        parse_recipe(make_recipe(rig={"stage": {"actuator": "Z9"}}), source="r.toml",
                     check_paths=False)
    assert exc.value.problems == [
        "r.toml: rig.stage.actuator: 'Z9' is not one of: Z906, Z912, Z925, Z806, Z812, Z825 "
        "(did you mean 'Z925'?)"]
    recipe = parse_recipe(make_recipe(rig={"stage": {"actuator": "z912"}}), check_paths=False)
    assert recipe.rig.stage is not None and recipe.rig.stage.actuator == "Z912"


def test_the_dry_run_checks_the_moves_against_a_lower_case_actuator(tmp_path, capsys):
    from inspection.cli import main

    recipe = tmp_path / "r.toml"
    recipe.write_text(make_recipe(rig={"stage": {"actuator": "z906"}},
                                  sweep={"start_mm": 5.95, "count": 4}))
    assert main(["run", "--dry-run", str(recipe), "--out", str(tmp_path / "runs")]) == 1
    assert "move to 6.0100 mm is outside the stage travel 0 .. 6 mm" in capsys.readouterr().out
