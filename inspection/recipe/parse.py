"""Reading a recipe: the TOML file, its top-level keys, and every section, all problems at once."""

from __future__ import annotations

import tomllib
from pathlib import Path

from inspection.errors import RecipeError
from inspection.recipe.criteria import read_acceptance, read_decision_rule
from inspection.recipe.fields import Checker, Rule
from inspection.recipe.options import read_options
from inspection.recipe.protocols import PROTOCOLS
from inspection.recipe.rig import read_rig
from inspection.recipe.specs import KINDS, PROTOCOL_TABLE, Recipe

_TOP_LEVEL = ("name", "kind", "description", "operator", "rig", "ocfn", "acceptance",
              *PROTOCOL_TABLE.values())


def load_recipe(path: str | Path) -> Recipe:
    """Read and validate a recipe file.

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Returns
    -------
    Recipe

    Raises
    ------
    RecipeError
        When the file is missing, is not TOML, or breaks any rule; ``.problems`` lists them all.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecipeError(f"{path}: cannot read the recipe ({exc.strerror})",
                          [f"{path}: cannot read the recipe"]) from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        problem = (f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at line {line}, "
                   f"offset {exc.start}); save the recipe as UTF-8")
        raise RecipeError(problem, [problem]) from None
    return parse_recipe(text, source=path)


def parse_recipe(text: str, *, source: str | Path = "<recipe>",
                 check_paths: bool = True) -> Recipe:
    """Parse and validate recipe text; relative file paths resolve against ``source``'s folder.

    The pipeline options (``Recipe.options``) and the camera table are checked here too, so
    whatever a run would refuse is refused before it starts. ``check_paths=False`` skips
    checking that the calibration file, the frame folder and a mono model exist (a resumed run
    uses the copies in its run folder).
    """
    source = Path(source)
    try:  # a UTF-8 byte-order mark (some Windows editors write one) is accepted and ignored
        data = tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        problem = f"{source}: not valid TOML: {exc}"
        raise RecipeError(problem, [problem]) from exc
    check = Checker(str(source))
    check.unknown(data, "", _TOP_LEVEL)
    name = check.value(data, "name", "", "string", required=True)
    if name is not None and not name.strip():
        check.problem("name", f"{name!r} is empty (it names the run folder); give a name such "
                              f"as {source.stem!r}")
        name = source.stem
    name = name or source.stem
    if name and any(c in name for c in "/\\ \t"):
        check.problem("name", f"{name!r} must not contain spaces or slashes (it names folders)")
    kind = check.value(data, "kind", "", "string", required=True, check=Rule(choices=KINDS))
    description = check.value(data, "description", "", "string") or ""
    operator = check.value(data, "operator", "", "string")
    rig = read_rig(check, data, source, check_paths)
    options = read_options(check, data, check_paths=check_paths)
    protocol = None
    if kind in KINDS:
        for other_kind, table in PROTOCOL_TABLE.items():
            if other_kind != kind and table in data:
                check.problem(table, f"belongs to kind {other_kind!r}, not {kind!r}")
        protocol = PROTOCOLS[kind](check, data)
        rig_table = data.get("rig")
        stage_given = isinstance(rig_table, dict) and "stage" in rig_table  # checked in read_rig
        if kind == "stage_sweep" and rig is not None and rig.stage is None and not stage_given:
            check.problem("rig.stage", "a stage_sweep needs a [rig.stage] table with a url")
    # criteria depend on the kind: an unknown kind is one problem, not one per criterion too
    acceptance = read_acceptance(check, data, kind) if kind in KINDS else ()
    rule = read_decision_rule(check, data)
    if check.problems or rig is None or protocol is None or options is None:
        problems = check.problems or [f"{source}: the recipe is incomplete"]
        count = len(problems)
        raise RecipeError(
            f"{source}: {count} problem{'s' if count > 1 else ''} in the recipe:\n  "
            + "\n  ".join(problems),
            problems,
        )
    return Recipe(name=name, kind=kind, source=source, text=text, rig=rig, protocol=protocol,
                  options=options, acceptance=acceptance, description=description,
                  operator=operator, decision_rule=rule)


__all__ = ["load_recipe", "parse_recipe"]
