"""Synthetic textures for the stereo tests: blurred noise, and cosines exact at any position."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np


def band_limited_texture(
    rng: np.random.Generator, n: int = 300, fmax: float = 1.2
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A sum of ``n`` random cosines (frequencies up to ``fmax`` rad/px) as a function of (x, y).

    Evaluating it at shifted coordinates renders an exactly shifted view, with no resampling.
    """
    ang = rng.uniform(0, 2 * np.pi, n)
    freq = fmax * np.sqrt(rng.uniform(0.02, 1, n))
    u, v, ph = freq * np.cos(ang), freq * np.sin(ang), rng.uniform(0, 2 * np.pi, n)
    amp = rng.uniform(0.5, 1, n)

    def at(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = np.zeros(np.broadcast(x, y).shape)
        for k in range(n):
            out += amp[k] * np.cos(u[k] * x + v[k] * y + ph[k])
        return out

    return at


def render_surface(h: int, w: int, disparity_at: Callable[[np.ndarray, np.ndarray], np.ndarray],
                   rng: np.random.Generator, *, noise: float = 1.0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """12-bit pair of a smooth surface given by its left-view disparity ``d_L(x, y)``, exactly.

    A :func:`band_limited_texture` drawn from ``rng``; the right pixel ``x_r`` sees the surface
    point ``x_l = x_r + d_L(x_l, y)`` (solved by fixed-point iteration, exact for slopes below
    1 px/px), then Gaussian read noise of ``noise`` levels. Returns left, right (uint16) and
    the true disparity on the left grid.
    """
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    x_l = xx + disparity_at(xx, yy)
    for _ in range(80):  # a contraction: 0.5 px/px leaves 0.5**80 of the start's error
        x_l = xx + disparity_at(x_l, yy)
    tex = band_limited_texture(rng)
    left, right = tex(xx, yy), tex(x_l, yy)
    sd = left.std()
    out = [np.clip(np.round(2048 + im / sd * 400 + rng.normal(0, noise, im.shape)), 0, 4095)
           .astype(np.uint16) for im in (left, right)]
    return out[0], out[1], disparity_at(xx, yy)


def blurred_texture(rng: np.random.Generator, sigma_px: float = 2.5) -> np.ndarray:
    """A 1400 x 1400 float32 texture: uniform noise blurred by ``sigma_px``, scaled to 0..1."""
    texture = cv2.GaussianBlur(rng.random((1400, 1400)).astype(np.float32), (0, 0), sigma_px)
    return (texture - texture.min()) / (texture.max() - texture.min())
