"""Tests of the scan-line hole filling (the Interp of eq. 8)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import griddata

from ocfn.errors import FrameError
from ocfn.interpolate import fill_holes


def _plane(height: int = 60, width: int = 80) -> np.ndarray:
    yy, xx = np.mgrid[0:height, 0:width]
    return (220.0 + 0.05 * xx - 0.03 * yy).astype(np.float32)


def test_valid_pixels_are_kept_and_planes_are_exact(rng):
    truth = _plane()
    depth = truth.copy()
    holes = rng.random(truth.shape) < 0.3
    holes[:, 0] = holes[:, -1] = holes[0] = holes[-1] = False  # interior holes: two-sided
    depth[holes] = np.nan
    filled = fill_holes(depth)
    assert filled.dtype == np.float32
    np.testing.assert_array_equal(filled[~holes], depth[~holes])
    np.testing.assert_allclose(filled[holes], truth[holes], atol=1e-3)


def test_agrees_with_griddata_linear_on_a_smooth_surface(rng):
    yy, xx = np.mgrid[0:80, 0:80]
    truth = (230.0 + 3.0 * np.sin(xx / 15.0) * np.cos(yy / 11.0)).astype(np.float32)
    depth = truth.copy()
    for _ in range(25):  # blob-shaped holes of 2–6 px
        r, c, s = rng.integers(5, 75), rng.integers(5, 75), rng.integers(1, 4)
        depth[r - s : r + s, c - s : c + s] = np.nan
    holes = np.isnan(depth)
    points = np.argwhere(~holes)
    reference = griddata(points, depth[~holes], np.argwhere(holes), method="linear")
    ours = fill_holes(depth)[holes]
    inside = np.isfinite(reference)
    difference = ours[inside] - reference[inside]
    assert np.abs(difference).max() < 0.2  # mm, on a surface of ±3 mm
    assert np.sqrt(np.mean(difference**2)) < 0.03
    ours_rms = np.sqrt(np.mean((ours - truth[holes]) ** 2))
    reference_rms = np.sqrt(np.mean((reference[inside] - truth[holes][inside]) ** 2))
    assert ours_rms < 1.5 * reference_rms


def test_where_restricts_the_work_and_float64_stays_float64():
    depth = _plane().astype(np.float64)
    depth[10:20, 10:20] = np.nan
    depth[40:45, 50:60] = np.nan
    where = np.zeros(depth.shape, dtype=bool)
    where[10:20, 10:20] = True
    filled = fill_holes(depth, where=where)
    assert filled.dtype == np.float64
    assert np.isfinite(filled[10:20, 10:20]).all()
    assert np.isnan(filled[40:45, 50:60]).all()


def test_one_sided_and_orphan_holes_are_filled():
    depth = np.full((5, 6), np.nan, dtype=np.float32)
    depth[0, 0] = 7.0  # only one valid pixel: every hole takes its value
    np.testing.assert_allclose(fill_holes(depth), np.full((5, 6), 7.0), rtol=1e-6)
    depth = np.full((3, 4), np.nan, dtype=np.float32)
    depth[1, 1] = 2.0
    depth[1, 3] = 4.0
    assert fill_holes(depth)[1].tolist() == [2.0, 2.0, 3.0, 4.0]


def test_bad_input_is_refused():
    with pytest.raises(FrameError, match="2-D"):
        fill_holes(np.zeros((2, 2, 2), dtype=np.float32))
    with pytest.raises(FrameError, match="float32 or float64"):
        fill_holes(np.zeros((2, 2), dtype=np.uint16))
    with pytest.raises(FrameError, match="no finite value"):
        fill_holes(np.full((2, 2), np.nan, dtype=np.float32))
    with pytest.raises(FrameError, match="where has shape"):
        fill_holes(np.zeros((2, 2), dtype=np.float32), where=np.ones((3, 3), bool))


def _step_scene(rng: np.random.Generator):
    """A near card (250 mm, x >= 40) before a far one (260 mm), and the image of it: two flat
    faces of different brightness with the sensor's noise; stereo holes on both sides of the edge
    (the far side's occluded strip and the near side's textureless face)."""
    h, w, edge = 30, 80, 40
    truth = np.where(np.arange(w)[None, :] >= edge, 250.0, 260.0).repeat(h, 0).astype(np.float32)
    image = np.where(truth < 255.0, 180.0, 120.0) + rng.normal(0.0, 2.0, truth.shape)
    stereo = truth + rng.normal(0.0, 0.05, truth.shape).astype(np.float32)
    stereo[:, 10:65] = np.nan  # 30 px hole on the far card, 25 px on the near one
    return truth, image.astype(np.float32), stereo, edge


def test_a_hole_across_a_step_is_filled_from_the_side_the_image_puts_each_pixel_on():
    rng = np.random.default_rng(11)
    truth, image, stereo, edge = _step_scene(rng)
    guided = fill_holes(stereo, guide=image)
    # every filled pixel within 3 px of the edge at most may read the other surface
    wrong = np.abs(guided - truth) > 1.0
    cols = np.nonzero(wrong.any(axis=0))[0]
    assert cols.size == 0 or np.abs(cols - edge).max() <= 3
    np.testing.assert_allclose(guided[:, 12:edge - 3], 260.0, atol=0.3)
    np.testing.assert_allclose(guided[:, edge + 3:63], 250.0, atol=0.3)
    valid = np.isfinite(stereo)
    np.testing.assert_array_equal(guided[valid], stereo[valid])
    plain = fill_holes(stereo)  # the scan-line ramp fattens both sides by far more
    ramp = np.nonzero((np.abs(plain - truth) > 1.0).any(axis=0))[0]
    assert np.abs(ramp - edge).max() > 10


def test_a_guide_without_edges_leaves_the_linear_interpolation():
    rng = np.random.default_rng(12)
    h, w = 20, 50
    plane = np.linspace(200.0, 210.0, w, dtype=np.float32)[None, :].repeat(h, 0)
    sparse = plane.copy()
    sparse[:, 5:45] = np.nan
    flat_image = (100.0 + rng.normal(0.0, 2.0, plane.shape)).astype(np.float32)
    np.testing.assert_allclose(fill_holes(sparse, guide=flat_image), fill_holes(sparse),
                               atol=1e-4)
    np.testing.assert_allclose(fill_holes(sparse, guide=flat_image), plane, atol=1e-3)
