"""The schema machinery: a section's keys, types, bounds and defaults declared once, on a class.

A recipe section is a dataclass (or, for the pipeline's parameter objects, any class whose
keyword arguments are annotated). Its field names are the allowed keys, its annotations the
types, its defaults the defaults; bounds and choices ride in the field's metadata::

    @dataclass(frozen=True)
    class ShotSpec:
        frames: int = field(default=1, metadata=rule(lo=1, hi=1000))

:func:`read_fields` checks a TOML table against such a class and returns the values given (the
class fills in its own defaults), and :class:`Checker` collects every problem with its key.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import math
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

_NO_DEFAULT: Any = dataclasses.MISSING


@dataclass(frozen=True)
class Rule:
    """Bounds and choices of one field (``lo``/``hi`` inclusive unless ``lo_open``)."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple[Any, ...] | None = None
    #: required in a recipe although the class has a default (e.g. a camera's scene)
    required: bool = False


def rule(*, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
         choices: Iterable[Any] | None = None, required: bool = False) -> dict[str, Rule]:
    """Field metadata declaring a :class:`Rule`: ``field(default=1, metadata=rule(lo=1))``."""
    return {"rule": Rule(lo, hi, lo_open, None if choices is None else tuple(choices), required)}


@dataclass(frozen=True)
class Problem:
    """One problem: the dotted key, the message and, for a wrong value, what was expected."""

    key: str
    message: str
    expected: str | None = None
    value: Any = None


#: value kinds: name -> (test, what is expected)
_KINDS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "integer": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "number": (lambda v: isinstance(v, int | float) and not isinstance(v, bool), "a number"),
    "string": (lambda v: isinstance(v, str), "a string"),
    "boolean": (lambda v: isinstance(v, bool), "true or false"),
    "integers": (lambda v: isinstance(v, list) and all(_KINDS["integer"][0](x) for x in v),
                 "a list of integers"),
    "table": (lambda v: isinstance(v, dict), "a table"),
}
_TYPES = {int: "integer", float: "number", str: "string", bool: "boolean"}


def show(value: Any) -> str:
    """A value with its TOML type, for messages: ``str 'big'``."""
    return f"{type(value).__name__} {value!r}"


def join(where: str, key: str) -> str:
    """The dotted key of ``key`` inside the table ``where``."""
    return f"{where}.{key}" if where else key


def _fmt(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


class Checker:
    """Reads typed values out of TOML tables, collecting every problem with file and key."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.found: list[Problem] = []

    @property
    def problems(self) -> list[str]:
        """Every problem as ``SOURCE: KEY: message``."""
        prefix = f"{self.source}: " if self.source else ""
        return [f"{prefix}{p.key}: {p.message}" for p in self.found]

    def problem(self, key: str, message: str, *, expected: str | None = None,
                value: Any = None) -> None:
        """Record a problem at the dotted ``key``."""
        self.found.append(Problem(key, message, expected, value))

    def table(self, parent: Mapping[str, Any], key: str, where: str, *,
              required: bool = False) -> dict[str, Any]:
        """The sub-table ``parent[key]`` (``{}`` when absent or not a table)."""
        value = parent.get(key)
        if value is None:
            if required:
                self.problem(join(where, key), "missing table (expected a [section])")
            return {}
        if not isinstance(value, dict):
            self.problem(join(where, key), f"expected a table, got {show(value)}",
                         expected="a table", value=value)
            return {}
        return value

    def unknown(self, table: Mapping[str, Any], where: str, allowed: Iterable[str]) -> None:
        """Report every key of ``table`` not in ``allowed`` (with the closest allowed name)."""
        allowed = tuple(allowed)
        for key in table:
            if key not in allowed:
                close = difflib.get_close_matches(str(key), allowed, n=1)
                hint = f"did you mean {close[0]!r}? " if close else ""
                self.problem(join(where, key),
                             f"unknown key ({hint}expected one of: {', '.join(allowed)})")

    def value(self, table: Mapping[str, Any], key: str, where: str, kind: str, *,
              required: bool = False, check: Rule | None = None) -> Any:
        """``table[key]`` checked against ``kind`` and ``check``; None when absent or mistyped.

        A number is returned as a float; every problem is recorded under ``where.key`` (a
        value out of range or not among the choices is reported and still returned).
        """
        full = join(where, key)
        test, expected = _KINDS[kind]
        value: Any = table.get(key)
        if value is None:
            if required:
                self.problem(full, f"missing (expected {expected})", expected=expected)
            return None
        if not test(value):
            self.problem(full, f"expected {expected}, got {show(value)}", expected=expected,
                         value=value)
            return None
        if kind == "number":
            value = float(value)
            if not math.isfinite(value):
                self.problem(full, f"{value!r} is not a finite number", expected="a finite number",
                             value=value)
                return None
        if kind == "integers":
            value = tuple(value)
        if check is not None:
            self._within(full, value, check)  # out of range: reported, still returned
        return value

    def _within(self, full: str, value: Any, check: Rule) -> bool:
        if check.choices is not None and value not in check.choices:
            choices = ", ".join(map(str, check.choices))
            close = difflib.get_close_matches(value, list(map(str, check.choices)), n=1) \
                if isinstance(value, str) else []
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            self.problem(full, f"{value!r} is not one of: {choices}{hint}",
                         expected=f"one of: {choices}", value=value)
            return False
        lo, hi = check.lo, check.hi
        if lo is not None and (value <= lo if check.lo_open else value < lo):
            self.problem(full, f"{_fmt(value)} is out of range (expected "
                               f"{'>' if check.lo_open else '>='} {_fmt(lo)})",
                         expected=f"{'>' if check.lo_open else '>='} {_fmt(lo)}", value=value)
            return False
        if hi is not None and value > hi:
            self.problem(full, f"{_fmt(value)} is out of range (expected <= {_fmt(hi)})",
                         expected=f"<= {_fmt(hi)}", value=value)
            return False
        return True


@dataclass(frozen=True)
class FieldDecl:
    """One key of a section: its name, value kind (None: read by the section), default, rule."""

    name: str
    kind: str | None
    default: Any
    rule: Rule | None

    @property
    def required(self) -> bool:
        return self.default is _NO_DEFAULT or (self.rule is not None and self.rule.required)


def _kind(hint: Any) -> str | None:
    """The value kind of a type hint (``X | None`` is ``X``: TOML has no null)."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _kind(args[0]) if len(args) == 1 else None
    if typing.get_origin(hint) is tuple and typing.get_args(hint)[1:] == (Ellipsis,):
        return "integers" if typing.get_args(hint)[0] is int else None
    if typing.get_origin(hint) is dict or hint is dict:
        return "table"
    return _TYPES.get(hint)


def _hints(obj: Any) -> dict[str, Any]:
    """Resolved annotations; none when one names a type only a type checker sees."""
    try:
        return typing.get_type_hints(obj)
    except NameError:
        return {}


def declared(cls: type) -> list[FieldDecl]:
    """The keys a class declares: its dataclass fields, else its ``__init__`` keyword arguments."""
    if dataclasses.is_dataclass(cls):
        hints = _hints(cls)
        out = []
        for f in dataclasses.fields(cls):
            default = f.default
            if f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            out.append(FieldDecl(f.name, _kind(hints.get(f.name)), default,
                                 f.metadata.get("rule")))
        return out
    hints = _hints(cls.__init__)  # type: ignore[misc]
    params = inspect.signature(cls.__init__).parameters.values()  # type: ignore[misc]
    return [FieldDecl(p.name, _kind(hints.get(p.name)),
                      _NO_DEFAULT if p.default is inspect.Parameter.empty else p.default, None)
            for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY]


def read_fields(check: Checker, table: Mapping[str, Any], where: str, cls: type, *,
                custom: Iterable[str] = (), extra: Iterable[str] = (),
                lenient: bool = False) -> dict[str, Any]:
    """Check ``table`` against the keys ``cls`` declares; return the values given, by name.

    Keys in ``custom`` are allowed but read by the caller (a box, a table of regions); a key
    whose type maps to no value kind is passed on as given, for the class to check;
    ``extra`` are further allowed keys that are not fields; ``lenient`` requires only the
    fields without a default (not those a rule marks required in a recipe). A missing
    required key or a wrong type is recorded and left out of the result (an out-of-range value
    is recorded and kept).
    """
    custom = set(custom)
    decls = declared(cls)
    check.unknown(table, where, [d.name for d in decls] + list(extra))
    values: dict[str, Any] = {}
    for decl in decls:
        if decl.name in custom:
            continue
        if decl.kind is None:  # a type no kind names: the class's constructor judges it
            if decl.name in table:
                values[decl.name] = table[decl.name]
            continue
        required = decl.default is _NO_DEFAULT if lenient else decl.required
        value = check.value(table, decl.name, where, decl.kind, required=required,
                            check=decl.rule)
        if value is not None:
            values[decl.name] = value
    return values


def build(check: Checker, where: str, cls: type, values: dict[str, Any]) -> Any:
    """``cls(**values)``; a ``ValueError`` it raises is a problem at ``where`` (or its field).

    None when a required value is missing (already reported) or the class refuses the values.
    """
    names = {d.name for d in declared(cls)}
    if any(d.default is _NO_DEFAULT and d.name not in values for d in declared(cls)):
        return None
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        first = str(exc).split(" ", 1)[0]
        check.problem(join(where, first) if first in names else where, str(exc))
        return None


__all__ = ["Checker", "FieldDecl", "Problem", "Rule", "build", "declared", "join",
           "read_fields", "rule", "show"]
