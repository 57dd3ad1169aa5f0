"""Fidelity: a lossless conversion matches the float reference exactly, in both timing modes."""

from __future__ import annotations

import numpy as np
import pytest
from convert_helpers import exact_float_network

from dsqn_converters import quantize_network
from dsqn_converters.fidelity import check_fidelity
from dsqn_converters.float_reference import float_q_values
from dsqn_sdk.registry import get_backend


def _rasters(n_in, B=64, T=10, seed=1):
    return (np.random.default_rng(seed).random((B, T, n_in)) < 0.35).astype(np.float32)


@pytest.mark.parametrize("timing_mode", ["snntorch", "spinnaker2"])
@pytest.mark.parametrize("reset", ["subtract", "zero"])
def test_lossless_conversion_equals_float_reference_times_scale(timing_mode, reset):
    net = exact_float_network(timing_mode=timing_mode, reset=reset, bias=True, beta_out=0.875)
    model, stats, _ = quantize_network(net, lam=1)
    assert [s.scale for s in stats] == [64.0, 64.0, 64.0]
    x = _rasters(net.layers[0].n_in)
    q_float = float_q_values(net, x)
    with get_backend("emulator") as be:
        be.prepare(model)
        out = be.infer_batch(x)
    np.testing.assert_allclose(np.asarray(out.output) / 64.0, q_float, rtol=1e-5, atol=1e-5)
    assert np.array_equal(out.actions, np.argmax(q_float, axis=1))
    assert np.ptp(q_float) > 0.5  # the network is not silent


def test_spinnaker2_reference_differs_from_snntorch_timing():
    net = exact_float_network()
    x = _rasters(net.layers[0].n_in)
    assert not np.allclose(float_q_values(net, x, "snntorch"), float_q_values(net, x, "spinnaker2"))


def test_check_fidelity_reports_full_agreement_for_a_lossless_conversion():
    net = exact_float_network()
    model, _, _ = quantize_network(net, lam=1)
    fid = check_fidelity(net, model, n_observations=40, episodes=1, seed=3)
    assert fid["status"] == "ok"
    assert fid["n_observations"] == 40
    assert fid["action_agreement"] == 1.0
    assert fid["potential_error_max"] < 1e-5
    ep = fid["episodes"]
    assert ep["float_rewards"] == ep["quantised_rewards"]


def test_check_fidelity_sees_a_broken_readout():
    net = exact_float_network()
    model, _, _ = quantize_network(net, lam=1)
    model.layers[-1].weight = -model.layers[-1].weight  # flips every Q-value's sign
    fid = check_fidelity(net, model, n_observations=40, seed=3)
    assert fid["action_agreement"] < 0.9
    assert fid["potential_error_max"] > 0.5


def test_check_fidelity_unknown_backend_is_reported_not_raised():
    net = exact_float_network()
    model, _, _ = quantize_network(net, lam=1)
    fid = check_fidelity(net, model, n_observations=5, backend="no-such-backend")
    assert fid["status"] == "unavailable"
    assert "no-such-backend" in fid["reason"]


def test_float_values_within_the_tie_tolerance_take_the_lowest_index_like_the_decoder():
    from dsqn_converters.fidelity import tie_aware_actions

    q = np.array([[1.0, 1.0 + 1e-7, 0.5], [0.2, 0.9, 0.9 + 2e-6], [0.0, 1.1, 1.0], [3.0, 1.0, 3.0 - 1e-3]])
    assert tie_aware_actions(q, 1e-5).tolist() == [0, 1, 1, 0]
    assert tie_aware_actions(q, 0.0).tolist() == np.argmax(q, axis=1).tolist() == [1, 2, 1, 0]
