"""Fixtures of the ocfn tests: the small rendered stereo scene (``tests.helpers.stereo_scene``)."""

from __future__ import annotations

import pytest

from tests.helpers.stereo_scene import make_scene


@pytest.fixture(scope="module")
def scene():
    """``(left, right, depth_mm)``: 12-bit views of a wall at 300 mm and a box face at 240 mm."""
    return make_scene()
