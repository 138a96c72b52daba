"""Shared pytest configuration: deterministic seeds and headless rendering."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("OPEN3D_CPU_RENDERING", "true")


@pytest.fixture
def rng() -> np.random.Generator:
    """A NumPy generator with a fixed seed, so every test is reproducible."""
    return np.random.default_rng(20261212)
