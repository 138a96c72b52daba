"""Debug logging in ``ocfn``: stage timings and fallbacks at DEBUG, nothing printed by default."""

from __future__ import annotations

import logging
import subprocess
import sys

import cv2
import numpy as np

from ocfn.fusion import fuse
from ocfn.refine import refine_disparity


def _pair(seed: int, h: int = 48, w: int = 96, shift: int = 12) -> tuple[np.ndarray, ...]:
    """A 12-bit pair of blurred noise, the right view the left moved by ``shift`` px."""
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.normal(0, 1, (h, w + shift)), (0, 0), 1.5)
    tex = 2048 + tex * (400 / tex.std())
    return tuple(np.clip(v, 0, 4095).astype(np.uint16) for v in (tex[:, shift:], tex[:, :w]))


def test_refinement_and_fusion_log_at_debug(caplog):
    left, right = _pair(2)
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


def test_nothing_is_printed_by_default():
    # a fresh interpreter, logging as an application leaves it when it configures nothing
    code = ("import numpy as np; from ocfn.refine import refine_disparity; "
            "rng = np.random.default_rng(3); "
            "left = (2048 + 400 * rng.standard_normal((48, 96))).astype(np.uint16); "
            "right = np.roll(left, -12, axis=1); "
            "refine_disparity(left, right, np.full(left.shape, 12.0, np.float32))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "" and done.stderr == ""
