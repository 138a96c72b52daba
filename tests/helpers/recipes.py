"""A minimal valid recipe as TOML text, changed by overrides: one factory instead of copies."""

from __future__ import annotations

import copy
import json
import re
from typing import Any

#: The smallest stage sweep ``parse_recipe`` accepts: virtual camera, simulated stage, 4 steps.
BASE: dict[str, Any] = {
    "name": "mini",
    "kind": "stage_sweep",
    "rig": {"camera": {"type": "virtual", "scene": "resolution-target"},
            "stage": {"url": "sim://"}},
    "sweep": {"start_mm": 5.0, "step_um": 30.0, "count": 4},
}

#: A 3-step sweep from 0 mm that runs end to end in seconds (``ocfn run`` tests).
MINI_SWEEP: dict[str, Any] = {
    "name": "mini-sweep",
    "rig": {"calibration": "from-camera", "camera": {"seed": 4},
            "stage": {"url": "sim://?time_scale=50"}},
    "ocfn": {"depth_range_mm": [180.0, 250.0]},
    "sweep": {"start_mm": 0.0, "count": 3, "settle_s": 0.0,
              "regions": {"box_px": [300, 300, 600, 600], "rows": 2, "cols": 2}},
}

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def make_recipe(**overrides: Any) -> str:
    """TOML text of ``BASE`` with ``overrides`` merged in.

    A dict merges into the table of the same name key by key, at any depth; any other value
    replaces; ``None`` removes the key (or the whole table). Keys keep their order, new keys come
    last. Tables are written ``[a.b]`` with their plain keys first; the criteria under
    ``acceptance`` are written inline (``slope = { within = [0.98, 1.02] }``), as recipes do.
    """
    return to_toml(_merge(BASE, overrides))


def mini_sweep(**overrides: Any) -> str:
    """``make_recipe`` of ``MINI_SWEEP`` with ``overrides`` merged in on top."""
    return make_recipe(**_merge(MINI_SWEEP, overrides))


def to_toml(data: dict[str, Any]) -> str:
    """Write a recipe dict as TOML text (strings, numbers, booleans, lists, tables)."""
    lines: list[str] = []
    _table(data, (), lines)
    return "\n".join(lines) + "\n"


def _merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in overrides.items():
        if value is None:
            out.pop(key, None)
        elif isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _inline(path: tuple[str, ...]) -> bool:
    return len(path) == 1 and path[0] == "acceptance"


def _table(data: dict[str, Any], path: tuple[str, ...], lines: list[str]) -> None:
    tables = {k: v for k, v in data.items() if isinstance(v, dict) and not _inline(path)}
    plain = {k: v for k, v in data.items() if k not in tables}
    if path and (plain or not tables):
        lines.append("[" + ".".join(_key(k) for k in path) + "]")
    lines.extend(f"{_key(k)} = {_value(v)}" for k, v in plain.items())
    for key, value in tables.items():
        _table(value, (*path, key), lines)


def _key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"make_recipe: cannot write {type(value).__name__} {value!r} as TOML")
