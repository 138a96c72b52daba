"""Tiny ONNX models with Depth Anything's signature, to exercise the real onnxruntime path."""

from __future__ import annotations

from pathlib import Path

import onnx
from onnx import TensorProto, helper


def save_model(graph, path: Path) -> Path:
    """Wrap ``graph`` in an opset-18 model, check it and save it to ``path``."""
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, path)
    return path


def mean_model(path: Path, *, input_name="image", size=("H", "W"), rank=4, out_dims=None):
    """A stand-in for Depth Anything: ``depth = mean over channels of image``, shape (1, H, W)."""
    in_shape = [1, 3, *size] if rank == 4 else [3, *size]
    x = helper.make_tensor_value_info(input_name, TensorProto.FLOAT, in_shape)
    y = helper.make_tensor_value_info("depth", TensorProto.FLOAT, out_dims or [1, *size])
    axes = helper.make_tensor("axes", TensorProto.INT64, [1], [1 if rank == 4 else 0])
    node = helper.make_node("ReduceMean", [input_name, "axes"], ["depth"], keepdims=0)
    return save_model(helper.make_graph([node], "mean", [x], [y], initializer=[axes]), path)
