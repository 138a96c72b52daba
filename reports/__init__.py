"""PDF acceptance reports and deviation maps, built from a finished run folder alone.

``build_report(run_dir, *, operator=None, out=None)`` is the entry point (``ocfn report`` and
the end of ``ocfn run`` call it); ``load_run`` reads and validates a run folder.
"""

from reports.build import build_report
from reports.errors import RenderUnavailable, ReportError
from reports.load import RunFolder, load_run

__all__ = ["RenderUnavailable", "ReportError", "RunFolder", "build_report", "load_run"]
