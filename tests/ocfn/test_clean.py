"""Cleaning: 8-connected components of the valid mask, small ones dropped."""

from __future__ import annotations

import numpy as np
import pytest

from ocfn.clean import remove_small_regions, valid_regions


def test_small_regions_removed_large_kept():
    d = np.full((40, 40), np.nan, np.float32)
    d[:20, :20] = 10.0  # 400 px
    d[30:35, 30:35] = 20.0  # 25 px
    out = remove_small_regions(d, min_region_px=200)
    assert np.isfinite(out[:20, :20]).all() and np.isnan(out[30:35, 30:35]).all()
    assert np.isnan(d).sum() == 40 * 40 - 425  # input untouched
    assert np.isfinite(remove_small_regions(d, min_region_px=25)).sum() == 425
    assert np.isfinite(remove_small_regions(d, min_region_px=0)).sum() == 425


def test_eight_connectivity_joins_diagonals():
    m = np.zeros((30, 30), bool)
    for i in range(30):
        m[i, i] = True  # a diagonal line: one 8-connected component of 30 px
    assert valid_regions(m, min_region_px=30).sum() == 30
    assert valid_regions(m, min_region_px=30, connectivity=4).sum() == 0


def test_empty_and_rules():
    assert not valid_regions(np.zeros((5, 5), bool)).any()
    with pytest.raises(ValueError, match="connectivity"):
        valid_regions(np.ones((5, 5), bool), connectivity=6)
    with pytest.raises(ValueError, match="2-D"):
        remove_small_regions(np.ones(5))
