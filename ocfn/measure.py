"""Measurements on a depth map: plane fits over regions and the planar segmentation.

The contract's names (``docs/contracts.md`` §1), from the modules that own them: the plane fits
in :mod:`ocfn.planes`, the segmentation in :mod:`ocfn.segment`.
"""

from __future__ import annotations

from ocfn.planes import (
    PlaneFit,
    back_project,
    fit_plane,
    grid_planes,
    intrinsics,
    mask_bbox,
    region_grid,
    region_mask,
)
from ocfn.segment import PlaneRegion, estimate_noise_mm, segment_planes

__all__ = ["PlaneFit", "PlaneRegion", "back_project", "estimate_noise_mm", "fit_plane",
           "grid_planes", "intrinsics", "mask_bbox", "region_grid", "region_mask",
           "segment_planes"]
