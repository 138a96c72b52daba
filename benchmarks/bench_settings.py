"""``--refine NAME=VALUE`` and ``--verify NAME=VALUE``: one setting of the refinement or the
match verification changed for a benchmark run, the same way in every benchmark that takes them;
and :func:`set_recipe_key`, one key of a bundled recipe's text changed for a variant run.

A value is a Python literal (``highpass=9``, ``warp_step=None``, ``second_look=True``); an
unknown name or a value the settings refuse stops the run with the message of the settings
class, which names the field.
"""

from __future__ import annotations

import argparse
import ast
import re
from typing import Any


def add_arguments(parser: argparse.ArgumentParser, *, verify: bool = True) -> None:
    """Add the repeatable ``--refine`` (and, with ``verify``, ``--verify``) options."""
    parser.add_argument("--refine", action="append", default=[], metavar="NAME=VALUE",
                        help="another RefineParams setting (a Python literal; repeatable), e.g. "
                             "highpass=9")
    if verify:
        parser.add_argument("--verify", action="append", default=[], metavar="NAME=VALUE",
                            help="another VerifyParams setting (repeatable), e.g. highpass=9")


def parse(items: list[str], what: str) -> dict[str, Any]:
    """``["name=literal", ...]`` as keyword arguments; a malformed item exits with a message."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.isidentifier():
            raise SystemExit(f"--{what} {item!r}: expected NAME=VALUE, e.g. highpass=9")
        try:
            out[name] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            raise SystemExit(f"--{what} {item!r}: {text!r} is not a Python literal") from None
    return out


def build(cls: type, items: list[str], what: str, **extra: Any) -> Any:
    """``cls(**parse(items), **extra)``, with a refused setting reported as a usage error."""
    try:
        return cls(**{**extra, **parse(items, what)})
    except (TypeError, ValueError) as exc:
        raise SystemExit(f"--{what}: {exc}") from None


def set_recipe_key(text: str, key: str, value: str, *, table: str | None = None) -> str:
    """Recipe text with its first ``key = ...`` line set to ``key = value``.

    Without such a line, the key is added at the top of ``[table]`` when ``table`` is given;
    otherwise (or without that table) the run stops with a message.
    """
    new, count = re.subn(rf"(?m)^{re.escape(key)}\s*=.*$", f"{key} = {value}", text, count=1)
    if count:
        return new
    header = f"\n[{table}]\n"
    if table is None or header not in text:
        raise SystemExit(f"recipe has no {key!r}" + (f" and no [{table}] table"
                                                     if table is not None else ""))
    return text.replace(header, f"{header}{key} = {value}\n", 1)
