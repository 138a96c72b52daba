"""Putting a built report in place: the ``--out`` check and the moves out of the staging folder.

A report is built in a hidden staging folder inside the run folder; only once its PDF exists
are the figures, clouds and PDF moved in, so a failed build leaves the run folder as it was.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from ocfn.io import write_bytes_atomic
from reports.errors import ReportError


def check_target(target: Path, run_dir: Path) -> None:
    """Refuse an ``--out`` that would overwrite anything but a PDF (a run folder's own files
    above all: its manifest, frames, depth maps)."""
    if target.is_dir():
        raise ReportError(f"{target}: --out must be a file path, not a folder")
    if not target.exists():
        if not target.parent.is_dir():
            raise ReportError(f"{target}: the folder {target.parent} does not exist")
        return
    with open(target, "rb") as f:
        is_pdf = f.read(5) == b"%PDF-"
    if not is_pdf:
        inside = run_dir.resolve() in target.resolve().parents
        what = "a file of the run folder" if inside else "an existing file that is not a PDF"
        raise ReportError(f"{target}: --out would overwrite {what}; refusing (give a new file "
                          f"name ending in .pdf)")


def move_in(staging: Path, run_dir: Path, *, stale: list[str]) -> None:
    """Move the staged figures and clouds into the run folder, file by file (atomic renames)."""
    for sub in ("figures", "clouds"):
        source = staging / sub
        if not source.is_dir():
            continue
        destination = run_dir / sub
        destination.mkdir(exist_ok=True)
        for item in sorted(source.iterdir()):
            os.replace(item, destination / item.name)
    for name in stale:  # a 3D view an earlier build left that this build could not render
        (run_dir / "figures" / name).unlink(missing_ok=True)


def place(pdf: Path, target: Path) -> None:
    """Rename the staged PDF onto ``target``; copy it atomically across file systems."""
    try:
        os.replace(pdf, target)
    except OSError as exc:
        if exc.errno != errno.EXDEV:
            raise
        write_bytes_atomic(target, pdf.read_bytes())


__all__ = ["check_target", "move_in", "place"]
