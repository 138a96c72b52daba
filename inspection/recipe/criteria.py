"""The ``[acceptance]`` table: the criteria each kind can judge and how they are written."""

from __future__ import annotations

import math
from typing import Any

from inspection.recipe.fields import Checker, Rule, show
from inspection.recipe.specs import Criterion
from runformat import DECISION_RULES

#: acceptance criteria each kind can judge: name -> (unit, description)
CRITERIA: dict[str, dict[str, tuple[str, str]]] = {
    "stage_sweep": {
        "slope": ("1", "step response slope (measured / commanded displacement)"),
        "offset_um": ("um", "step response offset"),
        "r2": ("1", "coefficient of determination of the linear fit"),
        "residual_rms_um": ("um", "RMS residual of the linear fit"),
        "max_deviation_um": ("um", "largest deviation from the linear fit"),
        "resolved_fraction": ("1", "fraction of steps resolved from the one before"),
        "smallest_resolved_step_um": ("um", "smallest commanded step resolved"),
        "repeatability_um": ("um", "repeatability (std of the step depth across frames)"),
    },
    "card_depth": {
        "max_error_pct": ("%", "largest card depth error"),
        "max_error_mm": ("mm", "largest card depth error"),
        "max_flatness_um": ("um", "largest card flatness (peak-to-valley)"),
        "cards_found": ("1", "number of cards matched to a nominal depth"),
    },
    "single_shot": {
        "valid_fraction": ("1", "fraction of pixels with a depth"),
        "max_flatness_um": ("um", "largest region flatness (peak-to-valley)"),
    },
    "calibration_capture": {
        "frames_captured": ("1", "number of calibration frames captured"),
        "rms_reprojection_px": ("px", "overall RMS reprojection error"),
    },
}
UNIT_ALIASES = {"µm": "um", "μm": "um", "percent": "%", "": "1"}


def read_acceptance(check: Checker, data: dict[str, Any],
                    kind: str | None) -> tuple[Criterion, ...]:
    """The ``[acceptance]`` criteria of a recipe of ``kind`` (``decision_rule`` is not one)."""
    table = check.table(data, "acceptance", "")
    known = CRITERIA.get(kind or "", {})
    out: list[Criterion] = []
    for name, spec in table.items():
        if name == "decision_rule":  # how the criteria are judged, read by parse_recipe
            continue
        key = f"acceptance.{name}"
        if name not in known:
            check.problem(key, f"unknown criterion for kind {kind!r} (expected one of: "
                               f"{', '.join(known) or 'none'})")
            continue
        if not isinstance(spec, dict):
            check.problem(key, f"expected {{ max = ..., unit = ... }}, {{ min = ... }} or "
                               f"{{ within = [lo, hi] }}, got {show(spec)}")
            continue
        check.unknown(spec, key, ("max", "min", "within", "unit", "description"))
        unit, description = known[name]
        given = spec.get("unit", unit)
        if UNIT_ALIASES.get(given, given) != unit:
            check.problem(f"{key}.unit", f"{given!r} does not match the criterion's unit "
                                         f"{unit!r}")
        limits = [k for k in ("max", "min", "within") if k in spec]
        if len(limits) != 1:
            check.problem(key, f"needs exactly one of max, min, within (got "
                               f"{', '.join(limits) or 'none'})")
            continue
        which = limits[0]
        if which == "within":
            pair = spec["within"]
            if (not isinstance(pair, list) or len(pair) != 2
                    or not all(isinstance(v, int | float) and not isinstance(v, bool)
                               and math.isfinite(v) for v in pair) or pair[0] > pair[1]):
                check.problem(f"{key}.within", f"expected [low, high], finite, low <= high, got "
                                               f"{show(pair)}")
                continue
            limit: float | tuple[float, float] = (float(pair[0]), float(pair[1]))
            comparison = "within"
        else:
            value = check.value(spec, which, key, "number", required=True)
            if value is None:
                continue
            limit, comparison = value, "<=" if which == "max" else ">="
        out.append(Criterion(name=name, comparison=comparison, limit=limit, unit=unit,
                             description=str(spec.get("description", description))))
    return tuple(out)


def read_decision_rule(check: Checker, data: dict[str, Any]) -> str:
    """``[acceptance] decision_rule``: how the criteria are judged with their uncertainty."""
    table = data.get("acceptance")
    if not isinstance(table, dict):
        return "guarded"
    rule = check.value(table, "decision_rule", "acceptance", "string",
                       check=Rule(choices=tuple(DECISION_RULES)))
    return rule or "guarded"
