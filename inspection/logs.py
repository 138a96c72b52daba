"""Logging for the ``ocfn`` command: how loud stderr is, and an optional log file.

Modules log through ``logging.getLogger(__name__)``; only the command line decides where the
records go. By default warnings and errors reach stderr; ``-v`` adds INFO (the stage's resends
and resynchronisations, the run's steps), ``-vv`` DEBUG. A log file records at least INFO, with
timestamps, whatever stderr shows. Records below WARNING from other libraries are left out.
"""

from __future__ import annotations

import argparse
import logging
import sys
from typing import TextIO

#: the packages whose INFO and DEBUG records are shown (others': warnings only)
OWN_PACKAGES = ("ocfn", "stage", "inspection", "reports", "exitcodes")
STDERR_FORMAT = "%(levelname)s %(name)s: %(message)s"
FILE_FORMAT = "%(asctime)s %(levelname)s %(name)s [%(threadName)s]: %(message)s"
_TAG = "_ocfn_handler"  # marks the handlers set_up_logging installed, so a second call replaces


class _CurrentStderr(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is at the time of the record (tests swap it), through
    ``tqdm.write`` once tqdm is in use, so that a record does not break a progress bar."""

    @property
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, value: TextIO) -> None:
        pass

    def emit(self, record: logging.LogRecord) -> None:
        tqdm = sys.modules.get("tqdm")
        if tqdm is None:
            super().emit(record)
            return
        try:
            tqdm.tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # noqa: BLE001 - logging's own rule: report, never raise
            self.handleError(record)


def _own_or_warning(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.WARNING or record.name.split(".")[0] in OWN_PACKAGES


def level_for(verbosity: int) -> int:
    """The stderr level for a ``-v`` count: 0 WARNING, 1 INFO, 2 or more DEBUG."""
    return logging.WARNING if verbosity <= 0 else logging.INFO if verbosity == 1 else logging.DEBUG


def set_up_logging(verbosity: int = 0, log_file: str | None = None) -> None:
    """Send log records to stderr at the level ``verbosity`` asks, and to ``log_file`` if given.

    Parameters
    ----------
    verbosity : int
        How often ``-v`` was given (see :func:`level_for`).
    log_file : str, optional
        A file to append every record at INFO or above to (DEBUG with ``-vv``).

    Raises
    ------
    OSError
        When the log file cannot be opened (the caller reports it).
    """
    root = logging.getLogger()
    for handler in [h for h in root.handlers if getattr(h, _TAG, False)]:
        root.removeHandler(handler)
        handler.close()
    level = level_for(verbosity)
    handlers: list[logging.Handler] = []
    console = _CurrentStderr()
    console.setLevel(level)
    console.setFormatter(logging.Formatter(STDERR_FORMAT))
    handlers.append(console)
    if log_file:
        file_handler = logging.FileHandler(log_file, encoding="utf-8")
        file_handler.setLevel(min(level, logging.INFO))
        file_handler.setFormatter(logging.Formatter(FILE_FORMAT))
        handlers.append(file_handler)
    for handler in handlers:
        handler.addFilter(_own_or_warning)
        setattr(handler, _TAG, True)
        root.addHandler(handler)
    root.setLevel(min(h.level for h in handlers))


def add_logging_options(parser: argparse.ArgumentParser, *, inherit: bool = False) -> None:
    """Add ``-v/--verbose`` (repeatable) and ``--log-file PATH`` to ``parser``.

    With ``inherit`` (a sub-command's parser) an option left out keeps the value given before
    the sub-command, so ``ocfn -v stage info`` and ``ocfn stage -v info`` both work.
    """
    default: object = argparse.SUPPRESS if inherit else None
    parser.add_argument("-v", "--verbose", dest="log_verbosity", action="count",
                        default=argparse.SUPPRESS if inherit else 0,
                        help="log more on stderr: -v progress (INFO), -vv details (DEBUG); "
                             "default warnings only")
    parser.add_argument("--log-file", dest="log_file", metavar="PATH", default=default,
                        help="also append the log (INFO or more, with times) to PATH")


__all__ = ["add_logging_options", "level_for", "set_up_logging"]
