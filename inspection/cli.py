"""The ``ocfn`` command line: one entry point, one sub-command module per package.

Each sub-command lives beside the code it drives and exposes ``register(subparsers)``, which adds
its parser and sets ``func`` to a handler ``(args) -> int``. Modules import their heavy
dependencies (NumPy, OpenCV, Open3D) inside the handlers, so ``ocfn --help`` stays fast.
``-v``/``--verbose`` and ``--log-file PATH`` before the sub-command (and after ``ocfn stage``)
set up logging (:mod:`inspection.logs`).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

import exitcodes
from inspection.logs import add_logging_options, set_up_logging

#: sub-command name -> module that registers it (order is the order of ``ocfn --help``)
COMMANDS: dict[str, str] = {
    "depth": "ocfn.cli",
    "stage": "stage.cli",
    "calibrate": "inspection.calibrate_cli",
    "veil": "ocfn.veil_cli",
    "run": "inspection.run_cli",
    "report": "reports.cli",
}


def _user_errors() -> tuple[type[BaseException], ...]:
    """Exception classes that describe bad input or a device problem (printed, not traced)."""
    classes: list[type[BaseException]] = []
    for module, name in (
        ("ocfn.errors", "OcfnError"),
        ("stage.errors", "StageError"),
        ("inspection.errors", "InspectionError"),
        ("reports.errors", "ReportError"),
    ):
        classes.append(getattr(importlib.import_module(module), name))
    return tuple(classes)


class _VersionAction(argparse.Action):
    """``--version``: print ``ocfn VERSION`` and exit, reading the version only when asked."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        from inspection import __version__

        print(f"{parser.prog} {__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """Build the ``ocfn`` parser with every registered sub-command."""
    parser = argparse.ArgumentParser(
        prog="ocfn",
        description="OCFN Inspect: metrology with a binocular metalens 3D camera.",
        epilog=exitcodes.help_epilog(),
    )
    parser.add_argument("--version", action=_VersionAction,
                        help="show program's version number and exit")
    add_logging_options(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module_name in COMMANDS.values():
        module = importlib.import_module(module_name)
        module.register(sub)
    add_logging_options(sub.choices["stage"], inherit=True)  # ``ocfn run -v`` is run's own
    return parser


def exit_code(exc: BaseException) -> int:
    """The exit status for an exception that ended a sub-command (``exitcodes``' table).

    A project error carries its own ``exit_code`` (bad input by default; the stage's and the
    camera's hardware errors theirs); an ``OSError`` is an I/O error; Ctrl-C is 130.
    """
    if isinstance(exc, KeyboardInterrupt):
        return exitcodes.INTERRUPTED
    code = getattr(exc, "exit_code", None)
    if isinstance(code, int):
        return code
    if isinstance(exc, OSError):
        return exitcodes.IO_ERROR
    return exitcodes.BAD_INPUT


def os_error_message(exc: OSError) -> str:
    """One line for an OS error: what failed, on which file, and why."""
    name = exc.filename if exc.filename is not None else ""
    why = exc.strerror or str(exc)
    return f"I/O error: {name}: {why}" if name else f"I/O error: {why}"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``ocfn`` command line; returns the process exit status (``exitcodes``)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        set_up_logging(args.log_verbosity, args.log_file)
    except OSError as exc:
        print(f"ocfn: error: --log-file: {os_error_message(exc)}", file=sys.stderr)
        return exitcodes.IO_ERROR
    user_errors = _user_errors()
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        print("ocfn: interrupted", file=sys.stderr)
        return exit_code(exc)
    except user_errors as exc:  # bad input or a device fault: a message, not a traceback
        print(f"ocfn {args.command}: error: {exc}", file=sys.stderr)
        return exit_code(exc)
    except OSError as exc:  # disk full, read-only folder...: the machine's, not the input's
        print(f"ocfn {args.command}: error: {os_error_message(exc)}", file=sys.stderr)
        return exit_code(exc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
