"""Tests of the monocular priors: the spec factory, guided, none and the real ONNX path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from onnx import TensorProto, helper

from ocfn.errors import ModelError, NoStereoMatchesError
from ocfn.image import normalise
from ocfn.mono import (
    MODEL_ENV,
    GuidedPrior,
    MonoDepth,
    NoPrior,
    OnnxPrior,
    clear_session_cache,
    load_mono,
    preprocess,
)
from ocfn.mono.onnx import IMAGENET_MEAN, IMAGENET_STD, _session, network_size
from tests.helpers.onnx_models import mean_model, save_model


def _identity_model(path: Path) -> Path:
    """A model whose output is its (1, 3, H, W) input: the wrong output rank."""
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, "H", "W"])
    y = helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 3, "H", "W"])
    node = helper.make_node("Identity", ["image"], ["depth"])
    return save_model(helper.make_graph([node], "identity", [x], [y]), path)


@pytest.fixture(autouse=True)
def _fresh_sessions():
    clear_session_cache()
    yield
    clear_session_cache()


def test_network_size_follows_depth_anything():
    assert network_size(1200, 1200) == (518, 518)
    h, w = network_size(1200, 1600)
    assert h == 518 and w % 14 == 0 and abs(w - 1600 * 518 / 1200) <= 7
    h, w = network_size(900, 500)
    assert w == 518 and h % 14 == 0 and h >= 518


def test_preprocess_normalises_grey_to_three_imagenet_channels():
    image = np.full((30, 40), 128, dtype=np.uint8)
    tensor = preprocess(image)
    assert tensor.shape == (1, 3, 518, 686) and tensor.dtype == np.float32
    expected = (128 / 255 - IMAGENET_MEAN) / IMAGENET_STD
    np.testing.assert_allclose(tensor[0, :, 100, 100], expected, rtol=1e-5)
    twelve_bit = np.full((30, 40), 2048, dtype=np.uint16)
    # the bit depth is declared, never read from the values: the pipeline hands the prior its
    # view normalised from the declared depth; an undeclared uint16 is full 16-bit
    np.testing.assert_allclose(
        preprocess(normalise(twelve_bit, 12))[0, 0, 0, 0], (2048 / 4095 - 0.485) / 0.229,
        rtol=1e-5,
    )
    np.testing.assert_allclose(
        preprocess(twelve_bit)[0, 0, 0, 0], (2048 / 65535 - 0.485) / 0.229, rtol=1e-5
    )


def test_onnx_prior_runs_the_real_session_and_resizes_back(tmp_path):
    path = mean_model(tmp_path / "mean.onnx")
    prior = load_mono(f"onnx:{path}")
    assert isinstance(prior, MonoDepth) and prior.kind == "inverse_depth"
    image = np.zeros((60, 80), dtype=np.uint8)
    image[:, 40:] = 255
    depth = prior.predict(image)
    assert depth.shape == (60, 80) and depth.dtype == np.float32
    dark = np.mean(-IMAGENET_MEAN / IMAGENET_STD)
    bright = np.mean((1 - IMAGENET_MEAN) / IMAGENET_STD)
    assert depth[30, 5] == pytest.approx(dark, abs=1e-3)
    assert depth[30, 75] == pytest.approx(bright, abs=1e-3)


def test_colour_and_fixed_size_models_are_accepted(tmp_path):
    path = mean_model(tmp_path / "fixed.onnx", size=(518, 518))
    prior = OnnxPrior(path)
    colour = np.full((50, 70, 3), 200, dtype=np.uint8)
    depth = prior.predict(colour)
    assert depth.shape == (50, 70)
    np.testing.assert_allclose(
        depth, np.mean((200 / 255 - IMAGENET_MEAN) / IMAGENET_STD), rtol=1e-4
    )


def test_session_is_created_once_per_path(tmp_path):
    path = mean_model(tmp_path / "mean.onnx")
    first = OnnxPrior(path)
    second = OnnxPrior(str(path))
    assert first._session is second._session is _session(path)


def test_model_path_from_the_environment(tmp_path, monkeypatch):
    path = mean_model(tmp_path / "env.onnx")
    monkeypatch.setenv(MODEL_ENV, str(path))
    assert load_mono("onnx").path == path
    monkeypatch.delenv(MODEL_ENV)
    with pytest.raises(ModelError, match=MODEL_ENV):
        load_mono("onnx")


def test_missing_and_malformed_model_files(tmp_path):
    with pytest.raises(ModelError, match="not found: .*absent.onnx"):
        load_mono(f"onnx:{tmp_path / 'absent.onnx'}")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"this is not a protobuf")
    with pytest.raises(ModelError, match="junk.onnx is not a loadable ONNX model"):
        OnnxPrior(junk)


def test_wrong_input_name_and_rank(tmp_path):
    named = mean_model(tmp_path / "named.onnx", input_name="frame")
    with pytest.raises(ModelError, match=r"named.onnx has inputs \['frame'\].*'image'"):
        OnnxPrior(named)
    rank3 = mean_model(tmp_path / "rank3.onnx", rank=3, out_dims=["H", "W"])
    with pytest.raises(ModelError, match=r"rank3.onnx input 'image' has shape .*\(1, 3, H, W\)"):
        OnnxPrior(rank3)


def test_wrong_output_shape(tmp_path):
    prior = OnnxPrior(_identity_model(tmp_path / "identity.onnx"))
    with pytest.raises(ModelError, match=r"identity.onnx returned an output of shape \(1, 3, "):
        prior.predict(np.zeros((20, 20), np.uint8))


def test_non_finite_model_output(tmp_path):
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, "H", "W"])
    y = helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, "H", "W"])
    axes = helper.make_tensor("axes", TensorProto.INT64, [1], [1])
    nodes = [
        helper.make_node("Sub", ["image", "image"], ["zero"]),
        helper.make_node("ReduceMean", ["zero", "axes"], ["mean"], keepdims=0),
        helper.make_node("Log", ["mean"], ["depth"]),  # log(0) = -inf everywhere
    ]
    graph = helper.make_graph(nodes, "log0", [x], [y], initializer=[axes])
    prior = OnnxPrior(save_model(graph, tmp_path / "log0.onnx"))
    with pytest.raises(ModelError, match="log0.onnx returned NaN or inf"):
        prior.predict(np.zeros((20, 20), np.uint8))


def test_unknown_spec():
    with pytest.raises(ModelError, match="unknown mono prior 'midas'"):
        load_mono("midas")
    with pytest.raises(ModelError, match="must be a string"):
        load_mono(None)


def _stereo_scene(rng):
    """Two planes split at an image edge; stereo missing in a band that crosses the edge."""
    image = (rng.random((80, 100)) * 60 + 40).astype(np.uint8)
    image[:, 50:] += 120  # a bright object on the right
    truth = np.where(np.arange(100)[None, :] < 50, 260.0, 230.0) * np.ones((80, 1))
    stereo = truth.astype(np.float32).copy()
    stereo[30:50, 20:80] = np.nan
    return image, truth, stereo


def test_guided_prior_propagates_stereo_and_keeps_the_edge(rng):
    image, truth, stereo = _stereo_scene(rng)
    prior = load_mono("guided")
    assert isinstance(prior, GuidedPrior) and prior.kind == "depth" and prior.needs_stereo
    for scale in (1.0, 0.5):
        dense = GuidedPrior(scale=scale).predict(image, stereo_depth=stereo)
        assert dense.dtype == np.float32 and np.isfinite(dense).all()
        error = np.abs(dense - truth)[np.isnan(stereo)]
        assert np.median(error) < 0.1 and np.percentile(error, 90) < 2.0  # mm; the step is 30 mm


def test_none_prior_is_the_interpolated_stereo(rng):
    image, _, stereo = _stereo_scene(rng)
    prior = load_mono("none")
    assert isinstance(prior, NoPrior)
    dense = prior.predict(image, stereo_depth=stereo)
    np.testing.assert_array_equal(dense[np.isfinite(stereo)], stereo[np.isfinite(stereo)])
    assert np.isfinite(dense).all()


def test_stereo_priors_need_stereo():
    image = np.zeros((10, 10), np.uint8)
    empty = np.full((10, 10), np.nan, np.float32)
    for prior in (GuidedPrior(), NoPrior()):
        with pytest.raises(NoStereoMatchesError):
            prior.predict(image, stereo_depth=empty)
    with pytest.raises(NoStereoMatchesError):
        GuidedPrior().predict(image)
    with pytest.raises(ValueError, match="smoothness"):
        GuidedPrior(smoothness=0)
    with pytest.raises(ValueError, match="scale"):
        GuidedPrior(scale=2)
