"""Synthetic inputs shared by the stereo tests: textures exact at any sub-pixel position."""

from __future__ import annotations

from collections.abc import Callable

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
