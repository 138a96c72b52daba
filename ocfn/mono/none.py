"""The ``none`` prior: stereo only, every hole interpolated."""

from __future__ import annotations

import numpy as np

from ocfn.errors import NoStereoMatchesError
from ocfn.interpolate import fill_holes

__all__ = ["NoPrior"]


class NoPrior:
    """Stereo only: the prior is ``Interp(D_abs)``, so eq. 3–8 return the interpolated stereo.

    The fit then gives ``a = 1, b = 0`` and ``C = 1`` everywhere, hence ``w = 1`` and
    ``D_fused = Interp(D_abs)``.
    """

    name = "none"
    kind = "depth"
    needs_stereo = True

    def predict(self, image: np.ndarray, *, stereo_depth: np.ndarray | None = None) -> np.ndarray:
        """The stereo depth with its holes filled, shape (H, W) float32 mm."""
        if stereo_depth is None or not np.isfinite(stereo_depth).any():
            raise NoStereoMatchesError(
                "mono 'none' interpolates the stereo depth, which has no valid pixel"
            )
        return fill_holes(np.asarray(stereo_depth, dtype=np.float32))
