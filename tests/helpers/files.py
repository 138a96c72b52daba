"""The repository root, file hashes, ``ocfn`` in a subprocess, and its messages' check.

The reliability tests assert two things each: the message the user sees (one line, no
traceback, the right exit status) and that nothing was lost or half-written (the files' sha256
before and after).
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def hashes(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder``, by relative path."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def run_ocfn(*args, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """``python -m inspection ARGS`` from the repository root, its output captured as text."""
    return subprocess.run([sys.executable, "-m", "inspection", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def no_traceback(err: str) -> None:
    """A user's error message: at least one line and no Python traceback."""
    assert "Traceback" not in err, err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert lines, "no message at all"
