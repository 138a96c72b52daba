"""The ``guided`` prior: edge-aware propagation of the stereo depth, guided by the image.

This is not a neural network. It is the embedded default because it needs no model file: the
cleaned stereo depth ``D`` and its validity mask ``M`` are each smoothed by OpenCV's fast global
smoother (``cv2.ximgproc``, a weighted-least-squares filter whose weights follow the edges of the
grey image), and their ratio ``FGS(D·M) / FGS(M)`` is the prior. The normalisation makes it a
confidence-weighted average of the stereo depth that spreads into textureless holes but stops at
image edges, so the prior keeps object boundaries that the stereo holes blur. It is computed at
``scale`` times the view size (area-averaged) and resized back, which costs a few milliseconds.
"""

from __future__ import annotations

import cv2
import numpy as np

from ocfn.errors import NoStereoMatchesError
from ocfn.interpolate import fill_holes
from ocfn.mono.base import as_grey_float

__all__ = ["GuidedPrior"]


class GuidedPrior:
    """Edge-aware, confidence-normalised propagation of the stereo depth (depth-like, mm).

    Parameters
    ----------
    smoothness : float
        The fast global smoother's lambda: larger spreads farther.
    sigma_color : float
        Edge sensitivity, in grey levels of 0–255: smaller stops at weaker edges.
    scale : float
        Working resolution relative to the view, in (0, 1].
    """

    name = "guided"
    kind = "depth"
    needs_stereo = True

    def __init__(
        self, *, smoothness: float = 10.0, sigma_color: float = 4.0, scale: float = 0.5
    ) -> None:
        if not smoothness > 0:
            raise ValueError(f"smoothness must be > 0, got {smoothness}")
        if not sigma_color > 0:
            raise ValueError(f"sigma_color must be > 0 grey levels, got {sigma_color}")
        if not 0 < scale <= 1:
            raise ValueError(f"scale must be in (0, 1], got {scale}")
        self.smoothness = float(smoothness)
        self.sigma_color = float(sigma_color)
        self.scale = float(scale)

    def predict(self, image: np.ndarray, *, stereo_depth: np.ndarray | None = None) -> np.ndarray:
        """Dense depth prior from ``image`` (H, W) and ``stereo_depth`` (H, W) mm, float32."""
        if stereo_depth is None:
            raise NoStereoMatchesError("mono 'guided' propagates the stereo depth; none was given")
        stereo_depth = np.asarray(stereo_depth, dtype=np.float32)
        grey = as_grey_float(image)
        if grey.shape != stereo_depth.shape:
            raise ValueError(
                f"image {grey.shape} and stereo depth {stereo_depth.shape} differ in shape"
            )
        valid = np.isfinite(stereo_depth)
        if not valid.any():
            raise NoStereoMatchesError(
                "mono 'guided' propagates the stereo depth, which has no valid pixel"
            )
        height, width = stereo_depth.shape
        # work relative to a reference depth: the smoother then filters small numbers
        reference = float(np.median(stereo_depth[valid]))
        mask = valid.astype(np.float32)
        weighted = np.where(valid, stereo_depth - np.float32(reference), np.float32(0.0))
        guide: np.ndarray = np.clip(grey * 255.0, 0, 255).astype(np.uint8)
        if self.scale < 1.0:
            size = (max(1, round(width * self.scale)), max(1, round(height * self.scale)))
            guide = cv2.resize(guide, size, interpolation=cv2.INTER_AREA)
            mask = cv2.resize(mask, size, interpolation=cv2.INTER_AREA)
            weighted = cv2.resize(weighted, size, interpolation=cv2.INTER_AREA)
        smoother = cv2.ximgproc.createFastGlobalSmootherFilter(
            guide, self.smoothness, self.sigma_color
        )
        numerator = smoother.filter(weighted)
        denominator = smoother.filter(mask)
        reached = denominator > 1e-4
        prior = np.full(denominator.shape, np.nan, dtype=np.float32)
        np.divide(numerator, denominator, out=prior, where=reached)
        if self.scale < 1.0:
            prior = cv2.resize(prior, (width, height), interpolation=cv2.INTER_LINEAR)
        if not np.isfinite(prior).all():  # pixels the smoother did not reach: interpolate
            prior = fill_holes(prior)
        prior += np.float32(reference)
        return prior
