"""The monocular prior interface (:class:`MonoDepth`) and the grey float view the priors read."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ocfn.image import normalise

__all__ = ["MONO_KINDS", "MonoDepth", "as_grey_float"]

#: what a prior's values are like: depth grows away from the camera, inverse depth shrinks
MONO_KINDS: tuple[str, ...] = ("depth", "inverse_depth")


@runtime_checkable
class MonoDepth(Protocol):
    """A dense relative depth predictor for one (rectified left) view.

    Attributes
    ----------
    name : str
        The spec that selects it (``"guided"``, ``"none"``, ``"onnx:PATH"``).
    kind : {"depth", "inverse_depth"}
        Whether larger values are farther (depth-like) or nearer (inverse-depth-like).
    needs_stereo : bool
        Whether :meth:`predict` needs ``stereo_depth`` (the guided and none backends do).
    """

    name: str
    kind: str
    needs_stereo: bool

    def predict(self, image: np.ndarray, *, stereo_depth: np.ndarray | None = None) -> np.ndarray:
        """Relative depth, shape (H, W) float32, finite everywhere, on ``image``'s grid."""
        ...


def as_grey_float(image: np.ndarray, bit_depth: int | None = None) -> np.ndarray:
    """A grey image as float32 in [0, 1] (:func:`ocfn.image.normalise`).

    Integer images are divided by the full scale of ``bit_depth`` (default the container's:
    255 for uint8, 65535 for uint16), never by a scale read from their values; float input is
    taken as already normalised (the pipeline hands the priors its normalised view).
    """
    return normalise(image, bit_depth)
