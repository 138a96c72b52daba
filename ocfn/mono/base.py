"""The monocular prior interface and the spec-string factory."""

from __future__ import annotations

import os
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from ocfn.errors import ModelError

__all__ = ["MONO_KINDS", "MonoDepth", "load_mono", "as_grey_float"]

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


def as_grey_float(image: np.ndarray) -> np.ndarray:
    """A grey image as float32 in [0, 1]: uint8 / 255, uint16 / 4095 (12-bit) or / 65535.

    Colour (H, W, 3) input (BGR, OpenCV's order) is converted to grey; float input in [0, 1] is
    kept, other float input is scaled by its own range.
    """
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] in (3, 4) and image.dtype in (np.uint8, np.uint16):
        code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        image = cv2.cvtColor(image, code)  # OpenCV's luma weights, dtype kept
    elif image.ndim == 3 and image.shape[2] in (3, 4):
        image = image[..., :3].mean(axis=2, dtype=np.float32)
    if image.ndim != 2:
        raise ValueError(f"image must be (H, W) grey or (H, W, 3) colour, got shape {image.shape}")
    if image.dtype == np.uint8:
        return image.astype(np.float32) / np.float32(255.0)
    if image.dtype == np.uint16:
        full = 4095.0 if int(image.max(initial=0)) <= 4095 else 65535.0
        return image.astype(np.float32) / np.float32(full)
    grey = image.astype(np.float32)
    if not np.isfinite(grey).all():
        raise ValueError("image holds NaN or inf values")
    low, high = float(grey.min()), float(grey.max())
    if low >= 0.0 and high <= 1.0:
        return grey
    return (grey - low) / np.float32(max(high - low, 1e-12))


def load_mono(spec: str) -> MonoDepth:
    """The prior a spec names: ``"guided"``, ``"none"``, ``"onnx:PATH"`` or ``"onnx"``.

    ``"onnx"`` without a path reads it from the ``OCFN_MONO_MODEL`` environment variable.
    Raises :class:`~ocfn.errors.ModelError` for an unknown spec or a missing/malformed model.
    """
    from ocfn.mono.guided import GuidedPrior
    from ocfn.mono.none import NoPrior
    from ocfn.mono.onnx import MODEL_ENV, OnnxPrior

    if not isinstance(spec, str):
        raise ModelError(f"mono spec must be a string, got {type(spec).__name__}")
    if spec == "guided":
        return GuidedPrior()
    if spec == "none":
        return NoPrior()
    if spec == "onnx" or spec.startswith("onnx:"):
        path = spec[5:] if spec.startswith("onnx:") else ""
        if not path:
            path = os.environ.get(MODEL_ENV, "")
            if not path:
                raise ModelError(
                    f"mono 'onnx' needs a model: give 'onnx:PATH' or set {MODEL_ENV} to the path "
                    "of an .onnx file (e.g. depth_anything_v2_vits.onnx)"
                )
        return OnnxPrior(path)
    raise ModelError(f"unknown mono prior {spec!r}: expected 'guided', 'none' or 'onnx:PATH'")
