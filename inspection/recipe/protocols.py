"""The protocol tables: ``[sweep]``, ``[cards]``, ``[shot]`` and ``[capture]``.

Keys, types, defaults and bounds are the fields of :mod:`inspection.recipe.specs`; what is
read here is only what a field's type cannot say (boxes, tables of regions, cross-checks).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from inspection.recipe.fields import Checker, Rule, build, join, read_fields, show
from inspection.recipe.specs import (
    CaptureSpec,
    CardSpec,
    GridSpec,
    NamedRegion,
    Protocol,
    ShotSpec,
    SweepSpec,
)


def _box(check: Checker, value: Any, key: str) -> tuple[int, int, int, int] | None:
    """``[x, y, width, height]`` in px, four integers with a positive size."""
    if (not isinstance(value, list) or len(value) != 4
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        check.problem(key, f"expected [x, y, width, height] in px (4 integers), got "
                           f"{show(value)}")
        return None
    x, y, w, h = value
    if x < 0 or y < 0 or w <= 0 or h <= 0:
        check.problem(key, f"{value} needs x, y >= 0 and width, height > 0 (px)")
        return None
    return (x, y, w, h)


def _regions(check: Checker, table: dict[str, Any], where: str) -> tuple[NamedRegion, ...]:
    """A table of ``name = [x, y, w, h]`` regions."""
    value = table.get("regions")
    if value is None:
        return ()
    full = join(where, "regions")
    if not isinstance(value, dict):
        check.problem(full, f"expected a table of name = [x, y, w, h], got {show(value)}")
        return ()
    out = []
    for name, box in value.items():
        parsed = _box(check, box, join(full, name))
        if parsed is not None:
            out.append(NamedRegion(str(name), parsed))
    return tuple(out)


def _sweep(check: Checker, data: dict[str, Any]) -> SweepSpec | None:
    table = check.table(data, "sweep", "", required=True)
    values = read_fields(check, table, "sweep", SweepSpec, custom=("regions",))
    step = values.get("step_um")
    if step is not None and step < 0.2:
        check.problem("sweep.step_um", f"{step:g} um is below the stage's 0.2 um minimum "
                                       f"increment")
    regions = check.table(table, "regions", "sweep")
    grid_values = read_fields(check, regions, "sweep.regions", GridSpec, custom=("box_px",))
    if "box_px" in regions and regions["box_px"] != "auto":
        grid_values["box_px"] = _box(check, regions["box_px"], "sweep.regions.box_px")
    grid: GridSpec = build(check, "sweep.regions", GridSpec, grid_values)
    if grid.rows * grid.cols < 2:
        check.problem("sweep.regions", "needs at least 2 regions (rows x cols) for a t-test")
    values["regions"] = grid
    sweep: SweepSpec | None = build(check, "sweep", SweepSpec, values)
    return sweep


def _cards(check: Checker, data: dict[str, Any]) -> CardSpec | None:
    table = check.table(data, "cards", "", required=True)
    values = read_fields(check, table, "cards", CardSpec, custom=("nominal_mm", "regions"))
    nominal = table.get("nominal_mm")
    pairs: list[tuple[str, float]] = []
    if not isinstance(nominal, dict) or not nominal:
        check.problem("cards.nominal_mm", f"expected a table of label = depth in mm, got "
                                          f"{show(nominal)}")
    else:
        for label in nominal:
            value = check.value(nominal, label, "cards.nominal_mm", "number",
                                check=Rule(lo=0.0, lo_open=True))
            if value is not None:
                pairs.append((str(label), value))
    regions = _regions(check, table, "cards")
    labels = {label for label, _ in pairs}
    for region in regions:
        if region.name not in labels:
            check.problem(f"cards.regions.{region.name}", "names no card in cards.nominal_mm")
    cards: CardSpec | None = build(check, "cards", CardSpec,
                                   {**values, "nominal_mm": tuple(pairs), "regions": regions})
    return cards


def _shot(check: Checker, data: dict[str, Any]) -> ShotSpec | None:
    table = check.table(data, "shot", "")
    values = read_fields(check, table, "shot", ShotSpec, custom=("regions",))
    shot: ShotSpec | None = build(check, "shot", ShotSpec,
                                  {**values, "regions": _regions(check, table, "shot")})
    return shot


def _capture(check: Checker, data: dict[str, Any]) -> CaptureSpec | None:
    table = check.table(data, "capture", "")
    values = read_fields(check, table, "capture", CaptureSpec, custom=("board",))
    board = table.get("board")
    if board is not None:
        if (not isinstance(board, list) or len(board) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 2
                           for v in board)):
            check.problem("capture.board", f"expected [columns, rows] of inner corners "
                                           f"(integers >= 2), got {show(board)}")
        else:
            values["board"] = (board[0], board[1])
    capture: CaptureSpec | None = build(check, "capture", CaptureSpec, values)
    return capture


#: the reader of each kind's protocol table
PROTOCOLS: dict[str, Callable[[Checker, dict[str, Any]], Protocol | None]] = {
    "stage_sweep": _sweep, "card_depth": _cards, "single_shot": _shot,
    "calibration_capture": _capture,
}

__all__ = ["PROTOCOLS"]
