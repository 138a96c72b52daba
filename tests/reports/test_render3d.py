"""Open3D offscreen rendering in a child process, and what happens when it cannot work."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from reports import render3d
from reports.deviation import grid_mesh, write_ply
from reports.render3d import RenderJob, probe_renderer, render_meshes


@pytest.fixture
def mesh(tmp_path):
    # 600 vertices: unless the worker subdivides it, Filament on llvmpipe takes 10 s or more per
    # frame for a mesh this small, and the watchdog gives up on it
    v, u = np.mgrid[0:20, 0:30].astype(np.float32)
    points = np.stack([u, -v, 2 * np.sin(u / 5)], axis=-1)
    colors = np.zeros((20, 30, 3), np.uint8)
    colors[..., 1] = 180
    vertices, vcolors, faces = grid_mesh(points, colors)
    return write_ply(tmp_path / "wave.ply", vertices, vcolors, faces=faces)


def test_renders_a_mesh_headless(mesh, tmp_path):
    import cv2

    out = tmp_path / "wave.png"
    outcome = render_meshes([RenderJob(mesh=mesh, out=out)], width=160, height=120)
    assert outcome.ok, outcome.reason
    image = cv2.imread(str(out))
    assert image.shape == (120, 160, 3)
    greenish = (image[..., 1].astype(int) - image[..., 2] > 40).mean()
    assert greenish > 0.05  # the green surface is in view, not just the background


def test_probe_reports_a_working_renderer():
    outcome = probe_renderer()
    assert outcome.ok, outcome.reason


def test_disabled_by_the_environment(mesh, tmp_path, monkeypatch):
    monkeypatch.setenv("OCFN_REPORT_3D", "off")
    outcome = render_meshes([RenderJob(mesh=mesh, out=tmp_path / "x.png")])
    assert not outcome.ok and "disabled by OCFN_REPORT_3D=off" in outcome.reason
    assert not (tmp_path / "x.png").exists()


def test_a_crashing_renderer_is_a_reason_not_a_crash(mesh, tmp_path, monkeypatch):
    monkeypatch.setattr(render3d, "_worker_command",
                        lambda args: [sys.executable, "-c", "import os; os.abort()"])
    outcome = render_meshes([RenderJob(mesh=mesh, out=tmp_path / "x.png")] * 2)
    assert not outcome.ok and outcome.rendered == []
    assert "failed for 2 of 2 views" in outcome.reason and "exit status" in outcome.reason


def test_a_stalled_renderer_is_stopped(mesh, tmp_path, monkeypatch):
    monkeypatch.setattr(render3d, "PER_IMAGE_S", 0.5)
    monkeypatch.setattr(render3d, "_worker_command",
                        lambda args: [sys.executable, "-c", "import time; time.sleep(30)"])
    outcome = render_meshes([RenderJob(mesh=mesh, out=tmp_path / "x.png")])
    assert not outcome.ok and "stalled twice" in outcome.reason
    assert outcome.seconds < 10
