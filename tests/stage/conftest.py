"""Fixtures for the stage tests."""

from __future__ import annotations

import pytest

from stage.kdc101 import KDC101
from tests.helpers.stage import make_sim


@pytest.fixture
def sim_stage():
    """A driver opened on a fast simulator; yields ``(stage, transport)``."""
    transport = make_sim()
    stage = KDC101(transport, url="sim://", margin_s=0.3, reply_timeout_s=0.1, speedup=50).open()
    try:
        yield stage, transport
    finally:
        stage.close()
