"""Fixtures for the report tests: synthetic run folders (``tests.helpers.runfolder``), PDFs.

Building a report costs a few seconds (its 3D views are ray cast on the CPU, well under a second
each), so each run folder is built once per session; tests that change a folder work on a copy.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import runfolder


@pytest.fixture(scope="session")
def sweep_run(tmp_path_factory) -> Path:
    """A 6-step sweep folder with its report built (3D views on)."""
    from reports import build_report

    root = tmp_path_factory.mktemp("sweep")
    run = runfolder.make_sweep_run(root, n_steps=6)
    build_report(run)
    return run


@pytest.fixture(scope="session")
def card_run(tmp_path_factory) -> Path:
    """A card folder (six cards, card 9 too far: FAIL) with its report built (3D views on).

    Its card outlines are small meshes with large triangles on screen, the kind that Filament on
    Mesa's lavapipe never finished rendering.
    """
    from reports import build_report

    root = tmp_path_factory.mktemp("cards")
    run = runfolder.make_card_run(root, fail_card="9")
    build_report(run, operator="Q. Engineer")
    return run


@pytest.fixture
def fresh_sweep(tmp_path) -> Path:
    """A small sweep folder without a report (3 steps), for tests that break or change it."""
    return runfolder.make_sweep_run(tmp_path, n_steps=3, size=(96, 72))


@pytest.fixture
def no_3d(monkeypatch) -> None:
    """Switch the Open3D views off for one test (the fallback path)."""
    monkeypatch.setenv("OCFN_REPORT_3D", "0")
