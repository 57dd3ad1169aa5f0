"""Quantisation: the paper's formula, per-layer vs global max, rounding, thresholds, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from dsqn_converters import ConversionError, FloatLayer, FloatNetwork, quantize_matrix, quantize_network
from dsqn_converters.quantize import parse_lambda

W1 = np.array([[0.5, -0.25], [1.0, 0.125]])  # max|w| = 1.0
W2 = np.array([[0.25, -0.5]])  # max|w| = 0.5


def small_net(w1=W1, w2=W2, bias=None) -> FloatNetwork:
    return FloatNetwork(
        layers=[FloatLayer("fc1", w1, np.asarray(0.5), np.asarray(0.8), "subtract", True, bias),
                FloatLayer("fc2", w2, np.asarray(1.0), np.asarray(1.0), "none", False)],
        env_id="MountainCar-v0", feature_scale=np.ones(1))


def test_per_layer_max_lambda1_hand_computed():
    model, stats, warnings = quantize_network(small_net(), lam=1, max_mode="per-layer", rounding="floor")
    # scale_1 = 127/1.0, scale_2 = 127/0.5; floor(w * scale)
    assert model.layers[0].weight.tolist() == [[63, -32], [127, 15]]
    assert model.layers[1].weight.tolist() == [[63, -127]]
    assert [s.scale for s in stats] == [127.0, 254.0]
    assert float(model.layers[0].threshold) == pytest.approx(0.5 * 127)
    assert model.metadata.quantization.clipped_fraction == [0.0, 0.0]
    assert warnings == []


def test_global_max_lambda1_hand_computed():
    model, stats, _ = quantize_network(small_net(), lam=1, max_mode="global")
    assert model.layers[0].weight.tolist() == [[63, -32], [127, 15]]
    assert model.layers[1].weight.tolist() == [[31, -64]]  # floor(0.25*127), floor(-0.5*127)
    assert [s.scale for s in stats] == [127.0, 127.0]
    assert model.metadata.quantization.max_abs_weight == [1.0, 1.0]


def test_lambda3_per_layer_clips_the_readout_and_warns():
    model, stats, warnings = quantize_network(small_net(), lam=3, max_mode="per-layer")
    # scale_1 = 381: [[190.5, -95.25], [381, 47.625]]; scale_2 = 762: [[190.5, -381]]
    assert model.layers[0].weight.tolist() == [[127, -96], [127, 47]]
    assert model.layers[1].weight.tolist() == [[127, -128]]
    assert model.metadata.quantization.clipped_fraction == [0.5, 1.0]
    assert float(model.layers[0].threshold) == pytest.approx(0.5 * 381)
    assert any("readout" in w and "fc2" in w and "100.0%" in w for w in warnings)


def test_lambda3_global_spares_the_small_readout():
    model, _, warnings = quantize_network(small_net(), lam=3, max_mode="global")
    assert model.layers[1].weight.tolist() == [[95, -128]]  # floor(0.25*381), clip(floor(-190.5))
    assert model.metadata.quantization.clipped_fraction == [0.5, 0.5]
    assert model.metadata.quantization.scale == [381.0, 381.0]


def test_per_layer_lambda_list():
    model, stats, _ = quantize_network(small_net(), lam="3,1", max_mode="per-layer")
    assert [s.scale for s in stats] == [381.0, 254.0]
    assert model.layers[1].weight.tolist() == [[63, -127]]
    assert model.metadata.quantization.lam == [3.0, 1.0]


def test_nearest_is_round_half_to_even_and_floor_goes_down():
    w = np.array([[0.5, 1.5, 2.5, -0.5, -1.5, 4.0, 300.0, -300.0]])
    q_near, clipped, zero = quantize_matrix(w, 1.0, "nearest")
    assert q_near.tolist() == [[0, 2, 2, 0, -2, 4, 127, -128]]
    q_floor, _, _ = quantize_matrix(w, 1.0, "floor")
    assert q_floor.tolist() == [[0, 1, 2, -1, -2, 4, 127, -128]]
    assert clipped == pytest.approx(2 / 8)
    assert zero == pytest.approx(2 / 8)


@pytest.mark.parametrize("rounding", ["floor", "nearest"])
def test_weights_on_the_grid_convert_back_to_their_integers(rounding):
    # W_int / scale stored in float32 (what quantisation-aware fine-tuning saves): without the grid guard
    # floor() turns every product that float32 puts a hair below n into n - 1
    rng = np.random.default_rng(3)
    w_int = rng.integers(-127, 128, size=(64, 64))
    w_int[0, 0] = 127
    scale = 127 / 0.7317
    stored = (w_int / scale).astype(np.float32).astype(np.float64)
    scale_again = 127 / np.max(np.abs(stored))
    assert np.any(np.floor(stored * scale_again) != w_int)  # the trap the guard closes
    q, _, _ = quantize_matrix(stored, scale_again, rounding)
    assert np.array_equal(q, w_int)


def test_grid_guard_leaves_weights_off_the_grid_alone():
    w = np.array([[2.0 - 2e-3, 2.0 - 5e-4, -1.0 + 5e-4, 0.9995]])
    q_floor, _, _ = quantize_matrix(w, 1.0, "floor")
    assert q_floor.tolist() == [[1, 2, -1, 1]]


def test_bias_is_scaled_into_the_integer_domain():
    model, _, _ = quantize_network(small_net(bias=np.array([0.1, -0.2])), lam=1)
    assert model.layers[0].bias.tolist() == pytest.approx([12.7, -25.4], rel=1e-6)


@pytest.mark.parametrize("mutate, layer, words", [
    (lambda n: n.layers[1].weight.__setitem__((0, 0), np.nan), "fc2", "NaN/inf"),
    (lambda n: n.layers[0].weight.__setitem__((1, 1), np.inf), "fc1", "NaN/inf"),
    (lambda n: setattr(n.layers[1], "weight", np.zeros((1, 2))), "fc2", "max|w| = 0"),
    (lambda n: setattr(n.layers[1], "weight", np.ones((1, 3))), "fc2", "mismatched layer sizes"),
])
def test_bad_weights_name_the_layer(mutate, layer, words):
    net = small_net(w1=W1.copy(), w2=W2.copy())
    mutate(net)
    with pytest.raises(ConversionError) as exc:
        quantize_network(net, lam=1)
    assert exc.value.layer == layer
    assert words in str(exc.value)


@pytest.mark.parametrize("lam", [0, -1, "1,0", "nan", "inf"])
def test_lambda_must_be_positive(lam):
    with pytest.raises(ConversionError, match="lambda must be finite and > 0"):
        quantize_network(small_net(), lam=lam)


def test_lambda_list_length_must_match():
    with pytest.raises(ConversionError, match="2 layers"):
        parse_lambda("3,3,1", 2)
    with pytest.raises(ConversionError, match="not a number"):
        parse_lambda("three", 2)


def test_provenance_and_quantization_are_recorded_in_the_file(tmp_path):
    from dsqn_sdk.format import read_qsnn, write_qsnn

    net = small_net()
    net.source_file, net.source_sha256 = "model.pt", "ab" * 32
    model, _, _ = quantize_network(net, lam="3,1", max_mode="per-layer", rounding="nearest")
    back = read_qsnn(write_qsnn(model, tmp_path / "m.qsnn"))
    q = back.metadata.quantization
    assert (q.lam, q.max_mode, q.rounding, q.scale) == ([3.0, 1.0], "per-layer", "nearest", [381.0, 254.0])
    assert q.max_abs_weight == [1.0, 0.5]
    p = back.metadata.provenance
    assert (p.source_file, p.source_sha256, p.converter_name) == ("model.pt", "ab" * 32, "dsqn_converters")
    assert back.layers[0].meta.name == "fc1"


def test_floor_bias_warning_for_wide_layers_only_with_floor():
    rng = np.random.default_rng(0)
    w1 = rng.uniform(-1, 1, size=(4, 64))
    w1[0, 0] = 1.0  # scale 127, threshold 0.5 -> 63.5; 64 inputs x -0.5 = -32 > 63.5 / 2
    net = small_net(w1=w1, w2=np.array([[0.5, -0.5, 0.25, 0.1]]))
    net.feature_scale = np.ones(32)
    _, _, warnings = quantize_network(net, lam=1, rounding="floor")
    assert any("floor rounding lowers" in w and "fc1" in w for w in warnings)
    _, _, warnings = quantize_network(net, lam=1, rounding="nearest")
    assert not any("floor rounding" in w for w in warnings)
