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

from ocfn.mono.base import MONO_KINDS, MonoDepth, load_mono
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
