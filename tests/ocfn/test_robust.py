"""The shared Huber IRLS (``ocfn.robust``) and the mask bounding box (``ocfn.planes``)."""

from __future__ import annotations

import numpy as np
import pytest

from ocfn.errors import FrameError
from ocfn.planes import mask_bbox
from ocfn.robust import huber_irls, huber_weights, mad_scale


def test_mad_scale_centred_or_about_zero():
    r = np.array([1.0, 2.0, 3.0, 4.0, 100.0])
    assert mad_scale(r, centred=True) == pytest.approx(1.4826 * 1.0)  # |r - 3| -> median 1
    assert mad_scale(r, centred=False) == pytest.approx(1.4826 * 3.0)


def test_huber_weights():
    np.testing.assert_allclose(huber_weights(np.array([-4.0, -1.0, 0.0, 0.5, 2.0]), 1.0),
                               [0.25, 1.0, 1.0, 1.0, 0.5])


def test_line_fit_resists_gross_outliers():
    rng = np.random.default_rng(7)
    x = rng.uniform(0, 10, 400)
    y = 2.0 * x + 1.0 + rng.normal(0, 0.1, x.size)
    y[::10] += 50.0  # one point in ten far off
    design = np.column_stack([x, np.ones_like(x)])

    def solve(weights):
        wd = design * weights[:, None]
        return np.linalg.solve(wd.T @ design, wd.T @ y)

    start = solve(np.ones_like(x))
    coef = huber_irls(solve, lambda c: y - design @ c, start, iterations=20, centred=True,
                      rtol=1e-9)
    assert abs(start[1] - 1.0) > 3  # ordinary least squares is pulled up by the outliers
    assert coef[0] == pytest.approx(2.0, abs=0.02)
    assert coef[1] == pytest.approx(1.0, abs=0.3)


def test_exact_fit_stops_at_once():
    calls = []

    def solve(weights):
        calls.append(weights)
        return np.array([1.0])

    out = huber_irls(solve, lambda c: np.zeros(5), np.array([1.0]), iterations=5,
                     centred=False, rtol=1e-9)
    assert out[0] == 1.0 and not calls  # zero scale: no reweighting


def test_mask_bbox():
    mask = np.zeros((6, 9), bool)
    assert mask_bbox(mask) == (0, 0, 0, 0)
    mask[2, 3] = mask[4, 7] = True
    assert mask_bbox(mask) == (3, 2, 5, 3)
    assert mask_bbox(mask[:, 1::2]) == (1, 2, 3, 3)  # non-contiguous views too
    with pytest.raises(FrameError, match="2-D"):
        mask_bbox(np.zeros(4, bool))
