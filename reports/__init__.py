"""PDF acceptance reports and deviation maps, built from a finished run folder alone.

``build_report(run_dir, *, operator=None, out=None)`` is the entry point (``ocfn report`` and
the end of ``ocfn run`` call it); ``load_run`` reads and validates a run folder.

``build_report``, ``load_run`` and ``RunFolder`` are loaded on first use (PEP 562), so that
importing ``reports.cli`` to build the ``ocfn`` parser pulls in neither NumPy nor reportlab.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from reports.errors import RenderUnavailable, ReportError

if TYPE_CHECKING:
    from reports.build import build_report
    from reports.load import RunFolder, load_run

__all__ = ["RenderUnavailable", "ReportError", "RunFolder", "build_report", "load_run"]

#: lazily exported name -> module that defines it
_LAZY: dict[str, str] = {
    "build_report": "reports.build",
    "load_run": "reports.load",
    "RunFolder": "reports.load",
}


def __getattr__(name: str) -> Any:
    """Import ``build_report``, ``load_run`` or ``RunFolder`` on first access."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'reports' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
