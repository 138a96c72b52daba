"""Deviation from a fitted plane, the colour scale, meshes and PLY files."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from reports.colors import deviation_rgb, deviation_scale_um, nice_ceiling
from reports.deviation import back_project, grid_mesh, plane_deviation, region_mask, write_ply
from tests.helpers import runfolder

GEOMETRY = runfolder.Geometry(120, 90)


def test_back_project_uses_P1():
    depth = np.full((2, 3), 200.0, np.float32)
    P1 = np.array([[1000.0, 0, 1.0, 0], [0, 1000.0, 0.5, 0], [0, 0, 1, 0]])
    points = back_project(depth, P1, origin=(10, 20))
    assert points.dtype == np.float32 and points.shape == (2, 3, 3)
    # pixel (u=10, v=20): X = (10 - 1) * 200 / 1000, Y = (20 - 0.5) * 200 / 1000
    np.testing.assert_allclose(points[0, 0], [1.8, 3.9, 200.0], rtol=1e-6)


def test_tilted_plane_with_a_bump_gives_the_bump_back(rng):
    box = (20, 15, 80, 60)
    truth = runfolder.plane_depth(GEOMETRY, center_mm=212.5, tilt_x_deg=1.5, tilt_y_deg=-0.7)
    bump = runfolder.bump_um(GEOMETRY, height_um=40.0, box=box)
    depth = (truth - bump / 1000.0 + rng.normal(0, 0.5e-3, truth.shape)).astype(np.float32)
    depth[30, 40] = np.nan
    region, bbox = region_mask(depth.shape, bbox_px=box)
    assert bbox == box
    dev = plane_deviation(depth, region, P1=GEOMETRY.P1, step=3, name="r0c0", tolerance_um=25)
    assert dev.residual_um.dtype == np.float32 and dev.residual_um.shape == (60, 80)
    assert dev.n_px == 80 * 60 - 1 and np.isnan(dev.residual_um[15, 20])
    # positive = towards the camera: the bump's top is the largest deviation, ~40 um above the
    # plane minus the plane's own shift towards the bump (least squares spreads it)
    top = np.unravel_index(np.nanargmax(dev.residual_um), dev.residual_um.shape)
    assert abs(top[1] - 0.3 * 80) <= 3 and abs(top[0] - 0.35 * 60) <= 3
    # the bump's height above the rest of the surface comes back within the noise
    assert dev.residual_um[top] - np.nanmedian(dev.residual_um) == pytest.approx(40.0, abs=2.5)
    assert 38.0 < dev.ptv_um < 47.0  # bump plus a few sigma of 0.5 um noise
    assert dev.normal[2] < 0
    flat = plane_deviation((truth + rng.normal(0, 0.5e-3, truth.shape)).astype(np.float32),
                           region, P1=GEOMETRY.P1)
    assert flat.rms_um == pytest.approx(0.5, rel=0.1)


def test_region_validation():
    with pytest.raises(ValueError, match=r"outside the 120 x 90 px depth map"):
        region_mask((90, 120), bbox_px=[100, 10, 40, 10])
    with pytest.raises(ValueError, match="the region is empty"):
        region_mask((90, 120), mask=np.zeros((90, 120), bool))
    depth = np.full((90, 120), np.nan, np.float32)
    with pytest.raises(ValueError, match="has 0 measured px; need >= 3"):
        plane_deviation(depth, np.ones((90, 120), bool), P1=GEOMETRY.P1)


def test_deviation_colours():
    rgb = deviation_rgb(np.array([0.0, 20.0, -20.0, 60.0, -60.0, 500.0, np.nan]),
                        tolerance_um=25.0, scale_um=100.0)
    assert rgb.dtype == np.uint8 and rgb.shape == (7, 3)
    green, warm, cool = rgb[[0, 1, 2]], rgb[[3, 5]], rgb[4]
    assert np.all(green[:, 1] > green[:, 0]) and np.all(green[:, 1] > green[:, 2])
    assert np.all(warm[:, 0] > warm[:, 2]) and cool[2] > cool[0]
    assert tuple(rgb[6]) == (150, 150, 150)
    assert tuple(rgb[5]) == (200, 20, 20)  # saturated beyond the scale
    with pytest.raises(ValueError, match="scale_um must be > 0"):
        deviation_rgb(np.zeros(2), tolerance_um=1.0, scale_um=0.0)


def test_one_scale_for_the_report():
    maps = [np.array([1.0, -3.0, np.nan]), np.array([70.0, 2.0])]
    assert deviation_scale_um(maps, [25.0, None]) == 100.0  # 99.5th pct of |d| ~ 69.7
    assert deviation_scale_um([np.array([np.nan])], [None]) == 1.0
    assert [nice_ceiling(v) for v in (0.3, 1.0, 2.2, 4.0, 7.0)] == [0.5, 1.0, 2.5, 5.0, 10.0]


def test_grid_mesh_and_ply_round_trip(tmp_path):
    v, u = np.mgrid[0:4, 0:5].astype(np.float32)
    points = np.stack([u, v, np.zeros_like(u)], axis=-1)
    points[0, 0] = np.nan
    colors = np.full((4, 5, 3), 200, np.uint8)
    vertices, vcolors, faces = grid_mesh(points, colors)
    assert len(vertices) == 19 and len(faces) == 2 * 3 * 4 - 1
    path = write_ply(tmp_path / "m.ply", vertices, vcolors, faces=faces)
    mesh = o3d.io.read_triangle_mesh(str(path))
    assert len(mesh.vertices) == 19 and len(mesh.triangles) == 23
    cloud = write_ply(tmp_path / "c.ply", vertices, vcolors,
                      scalars={"deviation_um": np.arange(19, dtype=np.float32)})
    read = o3d.io.read_point_cloud(str(cloud))
    np.testing.assert_allclose(np.asarray(read.points), vertices, atol=1e-6)
    np.testing.assert_allclose(np.asarray(read.colors)[0], [200 / 255] * 3, atol=1e-6)
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_vector_figures_are_saved_as_png_or_svg(tmp_path, monkeypatch):
    import sys

    from reports.figures import residuals_drawing, save_drawing

    steps = [{"commanded_um": 30.0 * i, "measured_um": 30.0 * i + 0.5 * (-1) ** i, "u_um": 1.0}
             for i in range(5)]
    drawing = residuals_drawing(steps, {"slope": 1.0, "offset_um": 0.0})
    png = save_drawing(drawing, tmp_path / "residuals")
    assert png.suffix == ".png" and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    monkeypatch.setitem(sys.modules, "pypdfium2", None)  # as if it were not installed
    svg = save_drawing(drawing, tmp_path / "residuals")
    assert svg.suffix == ".svg" and "residual (µm)" in svg.read_text(encoding="utf-8")


def test_deviation_maps_are_drawn_on_the_map_the_step_was_measured_on(fresh_sweep):
    import json

    import cv2

    from reports.assets import deviation_maps
    from reports.load import load_run

    manifest_path = fresh_sweep / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    stereo_path = fresh_sweep / manifest["steps"][0]["stereo_depth"]
    stereo = cv2.imread(str(stereo_path), cv2.IMREAD_UNCHANGED)
    stereo[:, : stereo.shape[1] // 2] = np.nan  # the stereo answered on the right half only
    cv2.imwrite(str(stereo_path), stereo)

    def maps() -> tuple[list[float], list[str]]:
        fitted, warnings = deviation_maps(load_run(fresh_sweep), {})
        return [float(np.isfinite(d.residual_um).mean()) for _, d in fitted if d.step == 0], [
            w for w in warnings if "of step 0" in w]

    on_fused, fused_warnings = maps()
    for step in manifest["steps"]:
        step["measure_on"] = "stereo"
    manifest_path.write_text(json.dumps(manifest))
    on_stereo, stereo_warnings = maps()
    # the left column's regions have no stereo: named, not drawn from the fused map's fill
    assert stereo_warnings and on_stereo
    # the right column's regions reach past the middle: a third of them has no stereo
    assert max(on_stereo) < 0.7
    # measured on the fused map, the same pixels are drawn: the fused map's measured ones (the
    # fixture's fused values differ from its stereo, so the refit's inliers differ a little)
    assert on_fused == pytest.approx(on_stereo, abs=0.01) and fused_warnings == stereo_warnings
