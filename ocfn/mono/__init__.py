"""Monocular relative depth priors behind one small interface (:class:`MonoDepth`).

Three backends, chosen by a spec string (``PipelineOptions.mono``, ``ocfn depth --mono``):

``"guided"`` (the embedded default)
    :class:`GuidedPrior`: an edge-aware propagation of the cleaned stereo depth guided by the
    image (OpenCV's fast global smoother with confidence normalisation). Not a neural network.
``"none"``
    :class:`NoPrior`: the stereo depth itself, every hole interpolated.
``"onnx:PATH"`` or ``"onnx"``
    :class:`OnnxPrior`: a Depth Anything V2 model (or any model with the same signature) run by
    onnxruntime; ``"onnx"`` alone reads the path from the ``OCFN_MONO_MODEL`` environment
    variable.
"""

from __future__ import annotations

import logging
import os

from ocfn.errors import ModelError
from ocfn.mono.base import MONO_KINDS, MonoDepth
from ocfn.mono.guided import GuidedPrior
from ocfn.mono.none import NoPrior
from ocfn.mono.onnx import MODEL_ENV, OnnxPrior, clear_session_cache, preprocess

__all__ = [
    "MONO_KINDS",
    "MODEL_ENV",
    "MonoDepth",
    "GuidedPrior",
    "NoPrior",
    "OnnxPrior",
    "clear_session_cache",
    "load_mono",
    "preprocess",
]

log = logging.getLogger(__name__)


def load_mono(spec: str) -> MonoDepth:
    """The prior a spec names: ``"guided"``, ``"none"``, ``"onnx:PATH"`` or ``"onnx"``.

    ``"onnx"`` without a path reads it from the ``OCFN_MONO_MODEL`` environment variable.
    Raises :class:`~ocfn.errors.ModelError` for an unknown spec or a missing/malformed model.
    """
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
            log.debug("mono 'onnx': the model path from %s: %r", MODEL_ENV, path)
            if not path:
                raise ModelError(
                    f"mono 'onnx' needs a model: give 'onnx:PATH' or set {MODEL_ENV} to the path "
                    "of an .onnx file (e.g. depth_anything_v2_vits.onnx)"
                )
        return OnnxPrior(path)
    raise ModelError(f"unknown mono prior {spec!r}: expected 'guided', 'none' or 'onnx:PATH'")
