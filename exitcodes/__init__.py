"""The exit statuses of every ``ocfn`` sub-command, in one place (README, "Exit codes").

A leaf module: it imports nothing from the project, so ``ocfn``, ``stage``, ``inspection`` and
``reports`` may all use it without breaking the one-way imports of ``docs/contracts.md``.

The table is :data:`TABLE` (the README's "Exit codes" table is generated from it and a test
keeps the two equal). A project error carries its code as ``exit_code``; an ``OSError`` is an
I/O error.
"""

from __future__ import annotations

OK = 0
FAIL = 1
BAD_INPUT = 2
LIMIT = 3
TIMEOUT = 4
CONNECTION = 5
MOTION = 6
DEVICE = 7
IO_ERROR = 8
NOT_METRIC = 9
INTERRUPTED = 130

#: (code, meaning) in the order of the README's table
TABLE: tuple[tuple[int, str], ...] = (
    (OK, "done; a run's verdict is PASS"),
    (FAIL, "a run's verdict is not PASS (FAIL, NOT CONCLUSIVE or INCOMPLETE), its report could "
           "not be built, a dry run found a plan that cannot succeed, or a calibration's RMS "
           "error is above --max-rms-px (nothing written)"),
    (BAD_INPUT, "bad input: a file, a field or an argument is wrong"),
    (LIMIT, "a stage target outside the travel (nothing was sent)"),
    (TIMEOUT, "a bounded wait for the hardware ran out"),
    (CONNECTION, "the stage connection was lost, could not be opened, or is in use"),
    (MOTION, "a move ended away from its target"),
    (DEVICE, "the hardware reported a fault (stage controller, camera)"),
    (IO_ERROR, "an input/output error: disk full, read-only or unwritable folder"),
    (NOT_METRIC, "the depth is not metric and ocfn depth --strict refused it (nothing was "
                 "written)"),
    (INTERRUPTED, "interrupted (Ctrl-C or SIGTERM)"),
)

def describe(code: int) -> str:
    """The meaning of an exit status (``"unknown"`` for one not in the table)."""
    return dict(TABLE).get(code, "unknown")


def help_epilog() -> str:
    """The table as a short text for ``--help``."""
    return "exit codes: " + ", ".join(f"{code} {text.split(':')[0]}" for code, text in TABLE)


__all__ = ["BAD_INPUT", "CONNECTION", "DEVICE", "FAIL", "INTERRUPTED", "IO_ERROR",
           "LIMIT", "MOTION", "NOT_METRIC", "OK", "TABLE", "TIMEOUT", "describe", "help_epilog"]
