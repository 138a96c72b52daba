"""Debug logging in ``ocfn``: stage timings and fallbacks at DEBUG, nothing printed by default."""

from __future__ import annotations

import logging

import numpy as np

from ocfn.fusion import fuse
from ocfn.refine import refine_disparity
from tests.ocfn.synthetic import band_limited_texture


def _pair(rng, h=48, w=96, d=12.0):
    tex = band_limited_texture(rng)
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    left, right = tex(xx, yy), tex(xx + d, yy)
    scale = 400 / left.std()
    return [np.clip(2048 + im * scale, 0, 4095).astype(np.uint16) for im in (left, right)]


def test_refinement_and_fusion_log_at_debug(caplog):
    rng = np.random.default_rng(2)
    left, right = _pair(rng)
    start = np.full(left.shape, 12.2, np.float32)
    with caplog.at_level(logging.DEBUG, logger="ocfn"):
        refine_disparity(left, right, start)
        stereo = np.full((20, 30), 250.0, np.float32)
        fuse(np.ones((20, 30), np.float32), stereo, mode="paper", kind="depth")
    messages = [r.getMessage() for r in caplog.records if r.levelno == logging.DEBUG]
    assert any(m.startswith("refine_disparity: 96×48 px") for m in messages), messages
    # a constant prior carries no scale: the fallback to the mean stereo depth is logged
    assert any("constant prior" in m for m in messages), messages
    assert {r.name for r in caplog.records} <= {"ocfn.refine.driver", "ocfn.fusion"}


def test_nothing_is_printed_by_default(capfd):
    rng = np.random.default_rng(3)
    left, right = _pair(rng)
    refine_disparity(left, right, np.full(left.shape, 12.0, np.float32))
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert not logging.getLogger("ocfn").isEnabledFor(logging.DEBUG)
