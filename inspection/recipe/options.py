"""The ``[ocfn]`` table: :class:`ocfn.pipeline.PipelineOptions`, built and checked while parsing.

The pipeline's classes are the declaration: the keys of ``[ocfn]`` are the fields of
``PipelineOptions``; ``[ocfn.stereo]``, ``[ocfn.refinement]`` and ``[ocfn.verify]`` are the
fields of ``StereoParams``, ``RefineParams`` and ``VerifyParams``. Types come from their
annotations and every rule their constructors enforce is reported as a recipe problem, so a dry
run refuses exactly what the run would.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from inspection.recipe.fields import Checker, build, read_fields, show

if TYPE_CHECKING:
    from ocfn.pipeline import PipelineOptions

#: fields of ``PipelineOptions`` read here rather than from their annotation
_CUSTOM = ("mono", "depth_range_mm")


def parameter_tables() -> dict[str, type]:
    """The option fields that are parameter objects, each given as a sub-table."""
    from ocfn.refine import RefineParams
    from ocfn.stereo import StereoParams
    from ocfn.verify import VerifyParams

    return {"stereo": StereoParams, "refinement": RefineParams, "verify": VerifyParams}


def read_options(check: Checker, data: dict[str, Any], *,
                 check_paths: bool = True) -> PipelineOptions | None:
    """The recipe's pipeline options (None when a problem was recorded)."""
    from ocfn.pipeline import PipelineOptions

    table = check.table(data, "ocfn", "")
    nested = parameter_tables()
    before = len(check.found)
    values = read_fields(check, table, "ocfn", PipelineOptions, custom=(*_CUSTOM, *nested))
    for name, cls in nested.items():
        if name not in table:
            continue
        where = f"ocfn.{name}"
        sub = table[name]
        if not isinstance(sub, dict):
            check.problem(where, f"expected a table, got {show(sub)}", expected="a table",
                          value=sub)
            continue
        params = build(check, where, cls, read_fields(check, sub, where, cls))
        if params is not None:
            values[name] = params
    mono = _mono(check, table, check_paths)
    if mono is not None:
        values["mono"] = mono
    depth_range = _depth_range(check, table)
    if depth_range is not None:
        values["depth_range_mm"] = depth_range
    # built even after a problem (from the values that were read), so that the rules the
    # constructor enforces on the other keys are reported in the same pass
    options: PipelineOptions | None = build(check, "ocfn", PipelineOptions, values)
    return None if len(check.found) > before else options


def _mono(check: Checker, table: dict[str, Any], check_paths: bool) -> str | None:
    """``mono``: the specs :func:`ocfn.mono.load_mono` accepts, and its model file."""
    from ocfn.mono.onnx import MODEL_ENV

    mono = check.value(table, "mono", "ocfn", "string")
    if mono is None:
        return None
    if mono in ("guided", "none"):
        return str(mono)
    if mono != "onnx" and not mono.startswith("onnx:"):
        check.problem("ocfn.mono", f"{mono!r} is not one of: guided, none, onnx, "
                                   f"onnx:MODEL.onnx", expected="guided, none or onnx:MODEL.onnx",
                      value=mono)
        return None
    model = mono[5:] or os.environ.get(MODEL_ENV, "")
    if not model:
        check.problem("ocfn.mono", f"{mono!r} needs a model: give \"onnx:MODEL.onnx\" or set "
                                   f"{MODEL_ENV} to the path of an .onnx file")
        return None
    if check_paths and not Path(model).is_file():
        check.problem("ocfn.mono", f"{mono!r}: the model {model} does not exist (a relative "
                                   f"path is taken from the working folder)")
        return None
    return str(mono)


def _depth_range(check: Checker, table: dict[str, Any]) -> tuple[float, float] | str | None:
    """``depth_range_mm``: ``[min, max]`` in mm, or ``"auto"`` (found by a coarse pass)."""
    rng = table.get("depth_range_mm")
    if rng is None or rng == "auto":
        return rng
    if (not isinstance(rng, list) or len(rng) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in rng)
            or not 0 < rng[0] < rng[1] < float("inf")):
        check.problem("ocfn.depth_range_mm", f"expected [min, max] in mm with 0 < min < max, "
                                             f"or \"auto\", got {show(rng)}",
                      expected="[min, max] in mm with 0 < min < max, or \"auto\"", value=rng)
        return None
    return (float(rng[0]), float(rng[1]))


__all__ = ["parameter_tables", "read_options"]
