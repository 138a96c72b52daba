"""Keep a layer's measurement away from its occluding edges.

On a card rig the fused depth map fattens a nearer card into the one behind it: on the white,
textureless faces the dense map takes the nearer depth beyond the true outline (by 8 to 53 px on
the virtual rig's cards), so a depth layer found on it reaches past the card's edge into the
farther card. The stereo pixels there are the card's outline itself, whose matching window
straddles both surfaces and reads a depth between them (0.4 to 0.8 mm far on the rig, ~15 px on
either side of the outline). On an occluded card, a strip of a few hundred pixels, they are a
third of the stereo pixels and tilt the plane.

:func:`trim_occluding_edges` drops a layer's pixels within ``margin_px`` of the layer's boundary
where the surface beyond it is farther (the occluding side); where the neighbour is nearer, the
nearer card's fattening already moved the boundary away from this card's outline.
"""

from __future__ import annotations

import numpy as np


def trim_occluding_edges(mask: np.ndarray, depth: np.ndarray, *, layer_mm: float,
                         margin_px: float, step_mm: float = 2.5) -> np.ndarray:
    """``mask`` less its pixels within ``margin_px`` of an edge onto a farther surface.

    Parameters
    ----------
    mask : ndarray, shape (H, W), bool
        One depth layer (a frontal object at about ``layer_mm``).
    depth : ndarray, shape (H, W), float, mm
        The depth map the layer was found on (NaN where unknown).
    layer_mm : float
        The layer's depth, mm.
    margin_px : float
        Distance from an occluding edge below which pixels are dropped, px; 0 keeps ``mask``.
    step_mm : float
        A neighbour is a farther surface when its depth exceeds ``layer_mm + step_mm``.

    Returns
    -------
    ndarray, shape (H, W), bool
        The trimmed mask (may be empty when the layer is narrower than the margin).
    """
    import cv2

    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2 or mask.shape != np.shape(depth):
        raise ValueError(f"mask {mask.shape} and depth {np.shape(depth)} must be one 2D shape")
    if margin_px < 0:
        raise ValueError(f"margin_px must be >= 0 px, got {margin_px}")
    if step_mm <= 0:
        raise ValueError(f"step_mm must be > 0 mm, got {step_mm}")
    if margin_px == 0 or not mask.any():
        return mask.copy()
    z = np.asarray(depth, dtype=np.float32)
    finite = np.isfinite(z)
    farther = finite & (np.where(finite, z, 0.0) > layer_mm + step_mm) & ~mask
    near_mask = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    edge = farther & near_mask  # the farther pixels that touch the layer
    if not edge.any():
        return mask.copy()
    distance = cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L2, 5)
    return mask & (distance > margin_px)


__all__ = ["trim_occluding_edges"]
