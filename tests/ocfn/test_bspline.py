"""The cubic B-spline against SciPy's (spline_filter1d + map_coordinates, order 3) as oracle."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from ocfn import bspline


def _oracle(row: np.ndarray, x: np.ndarray) -> np.ndarray:
    c = ndimage.spline_filter1d(row.astype(np.float64), order=3, mode="reflect")
    return ndimage.map_coordinates(c, [x], order=3, mode="reflect", prefilter=False)


@pytest.fixture
def image():
    rng = np.random.default_rng(5)
    return (1000 * rng.standard_normal((4, 80))).astype(np.float32)


def test_value_and_derivative_match_scipy(image):
    coeffs = bspline.coefficients(image)
    x = np.linspace(14.0, 65.0, 301)
    n = np.floor(x)
    n[n == x] -= 1  # f in (0, 1]
    f = (x - n).astype(np.float32)
    for r in range(image.shape[0]):
        rows = np.full((1, x.size), r, np.float32)
        value, slope = bspline.evaluate(coeffs, n.astype(np.float32)[None, :], f[None, :], rows)
        truth = _oracle(image[r], x)
        eps = 1e-4
        dtruth = (_oracle(image[r], x + eps) - _oracle(image[r], x - eps)) / (2 * eps)
        scale = np.abs(image).max()
        np.testing.assert_allclose(value[0], truth, rtol=0, atol=2e-6 * scale)
        np.testing.assert_allclose(slope[0], dtruth, rtol=0, atol=2e-5 * scale)


def test_coefficients_match_scipy_spline_filter(image):
    # the 25-tap FIR prefilter against SciPy's exact recursive one (|pole|**12 = 1.4e-7)
    c = bspline.prefiltered(image)
    truth = ndimage.spline_filter1d(image.astype(np.float64), order=3, axis=1, mode="reflect")
    np.testing.assert_allclose(c, truth, rtol=0, atol=2e-6 * np.abs(image).max())
    # on [n, n + 1] the cubic's a0..a3 are the B-spline basis applied to c[n-1..n+2]
    coeffs = bspline.coefficients(image)
    for n in (1, 17, 40, 77):
        taps = truth[:, n - 1:n + 3]
        for j in range(4):
            np.testing.assert_allclose(coeffs[j][:, n], taps @ bspline.BASIS[j].astype(np.float64),
                                       rtol=0, atol=4e-6 * np.abs(image).max())


def test_row_coordinates_are_cached_and_read_only():
    rows = bspline.row_coordinates(3, 5)
    assert rows is bspline.row_coordinates(3, 5)
    assert rows.dtype == np.float32 and not rows.flags.writeable
    np.testing.assert_array_equal(rows[:, 4], [0, 1, 2])


def test_interpolates_the_samples_and_strips_agree(image):
    coeffs = bspline.coefficients(image)
    np.testing.assert_allclose(coeffs[0][:, 14:-14], image[:, 14:-14], rtol=0, atol=1e-3)
    part = [np.empty((2, 80), np.float32) for _ in range(4)]
    bspline.coefficients_into(image[1:3], part)  # x-only filters: rows are independent
    for whole, strip in zip(coeffs, part, strict=True):
        np.testing.assert_array_equal(whole[1:3], strip)


def test_pool_strips_and_halo():
    from ocfn.pool import halo, shared_pool, strips

    assert strips(10, 4) == [(0, 4), (4, 8), (8, 10)]
    assert halo((4, 8), 10, 3) == (1, 10, 3, 7)
    assert halo((0, 4), 10, 3) == (0, 7, 0, 4)
    assert shared_pool() is shared_pool()
    with pytest.raises(ValueError):
        strips(10, 0)
