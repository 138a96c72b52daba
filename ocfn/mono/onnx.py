"""The ``onnx:PATH`` prior: Depth Anything V2 (or a model with its signature) via onnxruntime.

Signature expected of the model: one input ``image`` (``pixel_values`` is accepted too, the name
Hugging Face exports use), float32, shape (1, 3, H, W); one output, shape (1, H, W) (or
(1, 1, H, W)), the affine-invariant **inverse** depth (disparity-like: larger is nearer).

Preprocessing is Depth Anything V2's own: grey is repeated to 3 channels in [0, 1]; the image is
resized with bicubic interpolation so that its short side is 518 px, keeping the aspect ratio,
both sides rounded to multiples of 14 (the ViT patch size), and normalised with the ImageNet
mean and standard deviation. A model exported with a fixed input size is fed that size instead.
The output is resized back to the view with bilinear interpolation.

Using the real model: export or obtain ``depth_anything_v2_vits.onnx`` (the ViT-S model is
Apache-2.0) and pass ``--mono onnx:/path/to/depth_anything_v2_vits.onnx`` or set
``OCFN_MONO_MODEL=/path/to/depth_anything_v2_vits.onnx`` and pass ``--mono onnx``.
The onnxruntime session is created once per model file and cached.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from ocfn.errors import ModelError
from ocfn.mono.base import as_grey_float

__all__ = ["MODEL_ENV", "OnnxPrior", "clear_session_cache", "preprocess", "network_size"]

log = logging.getLogger(__name__)

#: environment variable holding the model path for the bare ``"onnx"`` spec
MODEL_ENV = "OCFN_MONO_MODEL"
#: Depth Anything V2's input geometry and normalisation
SHORT_SIDE = 518
PATCH = 14
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
INPUT_NAMES = ("image", "pixel_values")

_SESSIONS: dict[tuple[str, int, int], object] = {}
_LOCK = threading.Lock()


def clear_session_cache() -> None:
    """Forget every cached onnxruntime session."""
    with _LOCK:
        _SESSIONS.clear()


def network_size(height: int, width: int) -> tuple[int, int]:
    """Depth Anything's input size for a view: short side 518, both multiples of 14.

    >>> network_size(1200, 1200), network_size(1200, 1600)
    ((518, 518), (518, 686))
    """
    scale = SHORT_SIDE / min(height, width)

    def multiple(length: float) -> int:
        rounded = int(round(length / PATCH)) * PATCH
        if rounded < SHORT_SIDE:  # never below the short side (the model's lower bound)
            rounded = int(np.ceil(length / PATCH)) * PATCH
        return max(rounded, PATCH)

    return multiple(height * scale), multiple(width * scale)


def preprocess(image: np.ndarray, size: tuple[int, int] | None = None) -> np.ndarray:
    """The network input for one view: (1, 3, h, w) float32, ImageNet-normalised.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        uint8, uint16 (12- or 16-bit) or float in [0, 1].
    size : (h, w), optional
        Network input size; default :func:`network_size` of the view.
    """
    grey = as_grey_float(image)
    height, width = grey.shape
    net_h, net_w = size if size is not None else network_size(height, width)
    resized = cv2.resize(grey, (net_w, net_h), interpolation=cv2.INTER_CUBIC)
    np.clip(resized, 0.0, 1.0, out=resized)
    chw = (resized[None, :, :] - IMAGENET_MEAN[:, None, None]) / IMAGENET_STD[:, None, None]
    return chw[None].astype(np.float32)


def _session(path: Path):
    """The cached onnxruntime session for a model file (keyed by path, size and mtime)."""
    import onnxruntime as ort

    stat = path.stat()
    key = (str(path), stat.st_size, stat.st_mtime_ns)
    with _LOCK:
        cached = _SESSIONS.get(key)
        if cached is not None:
            return cached
        options = ort.SessionOptions()
        options.log_severity_level = 3
        began = time.perf_counter()
        try:
            session = ort.InferenceSession(
                str(path), sess_options=options, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises several private types for bad files
            raise ModelError(f"mono model {path} is not a loadable ONNX model: {exc}") from exc
        log.debug("onnxruntime session for %s created in %.3f s", path,
                  time.perf_counter() - began)
        _SESSIONS[key] = session
        return session


class OnnxPrior:
    """A Depth Anything V2-style model run by onnxruntime (inverse-depth-like output).

    Parameters
    ----------
    path : str or Path
        The ``.onnx`` file. Checked (exists, loads, has the expected signature) on creation.
    """

    kind = "inverse_depth"
    needs_stereo = False

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path).expanduser()
        self.name = f"onnx:{self.path}"
        if not self.path.is_file():
            raise ModelError(f"mono model file not found: {self.path} (expected an .onnx file)")
        session = _session(self.path)
        inputs = session.get_inputs()
        if len(inputs) != 1 or inputs[0].name not in INPUT_NAMES:
            names = [i.name for i in inputs]
            raise ModelError(
                f"mono model {self.path} has inputs {names}; expected one input named 'image' "
                "(float32, shape (1, 3, H, W))"
            )
        shape = inputs[0].shape
        channels_ok = len(shape) == 4 and (shape[1] == 3 or not isinstance(shape[1], int))
        if not channels_ok:
            raise ModelError(
                f"mono model {self.path} input {inputs[0].name!r} has shape {shape}; expected "
                "(1, 3, H, W)"
            )
        if len(session.get_outputs()) < 1:
            raise ModelError(f"mono model {self.path} has no output; expected depth (1, H, W)")
        fixed = [d for d in shape[2:] if isinstance(d, int) and d > 0]
        self._fixed_size: tuple[int, int] | None = (
            (fixed[0], fixed[1]) if len(fixed) == 2 else None)
        self._input = inputs[0].name
        self._session = session

    def predict(self, image: np.ndarray, *, stereo_depth: np.ndarray | None = None) -> np.ndarray:
        """Relative inverse depth on ``image``'s grid, shape (H, W) float32."""
        grey = as_grey_float(image)
        height, width = grey.shape
        tensor = preprocess(grey, self._fixed_size)
        try:
            (output,) = self._session.run(None, {self._input: tensor})[:1]
        except Exception as exc:
            raise ModelError(
                f"mono model {self.path} failed on input {tensor.shape}: {exc}"
            ) from exc
        output = np.asarray(output)
        if output.ndim == 4 and output.shape[:2] == (1, 1):
            output = output[:, 0]
        if output.ndim != 3 or output.shape[0] != 1 or min(output.shape[1:]) < 1:
            raise ModelError(
                f"mono model {self.path} returned an output of shape {output.shape}; expected "
                f"(1, H, W) inverse depth for an input of {tensor.shape}"
            )
        depth = output[0].astype(np.float32, copy=False)
        if not np.isfinite(depth).all():
            raise ModelError(f"mono model {self.path} returned NaN or inf values")
        return cv2.resize(depth, (width, height), interpolation=cv2.INTER_LINEAR)
