"""The reference emulator: golden comparison with snnTorch, hand-worked ticks, input forms, counts, errors."""

from __future__ import annotations

import numpy as np
import pytest
import snntorch as snn
import torch
import torch.nn as nn
from conftest import random_model

from dsqn_backends.emulator import MAX_NEURONS_PER_LAYER, EmulatorBackend
from dsqn_sdk.backend import UnsupportedModel
from dsqn_sdk.energy import spinnaker2_model_energy
from dsqn_sdk.format.build import build_model
from dsqn_sdk.spikes import SpikeInputError, raster_to_spike_lists
from dsqn_sdk.torch_dsqn import DSQN, DSQNConfig

ENGINES = ["numpy", "numba"]


def emulator(model, engine):
    backend = EmulatorBackend(engine=engine)
    backend.prepare(model)
    return backend


# ----------------------------------------------------------------------------- golden: real snnTorch
def snntorch_reference(weights, biases, thresholds, betas, reset, reset_delay, raster):
    """Plain nn.Linear + snn.Leaky network; returns readout membrane trace and hidden spike trains."""
    fcs, lifs = [], []
    for k, w in enumerate(weights):
        fc = nn.Linear(w.shape[1], w.shape[0], bias=biases[k] is not None)
        with torch.no_grad():
            fc.weight.copy_(torch.tensor(w, dtype=torch.float32))
            if biases[k] is not None:
                fc.bias.copy_(torch.tensor(biases[k], dtype=torch.float32))
        fcs.append(fc)
        last = k == len(weights) - 1
        lifs.append(snn.Leaky(beta=torch.tensor(betas[k]), threshold=torch.tensor(thresholds[k]),
                              reset_mechanism="none" if last else reset, reset_delay=reset_delay))
    x_all = torch.tensor(raster[None], dtype=torch.float32)
    mems = [torch.zeros(1, fc.out_features) for fc in fcs]
    spikes = [[] for _ in fcs[:-1]]
    trace = []
    with torch.no_grad():
        for t in range(raster.shape[0]):
            x = x_all[:, t]
            for k, (fc, lif) in enumerate(zip(fcs, lifs)):
                spk, mems[k] = lif(fc(x), mems[k])
                if k < len(fcs) - 1:
                    spikes[k].append(spk[0].numpy().astype(np.uint8))
                    x = spk
            trace.append(mems[-1][0].numpy().copy())
    return np.array(trace), [np.array(s) for s in spikes]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("reset_delay", [True, False])
@pytest.mark.parametrize("reset", ["subtract", "zero"])
@pytest.mark.parametrize("per_neuron", [False, True])
def test_snntorch_mode_matches_real_snntorch(engine, reset_delay, reset, per_neuron):
    rng = np.random.default_rng(7)
    sizes = (8, 24, 20, 3)
    weights = [rng.integers(-40, 60, size=(b, a)).astype(np.int8) for a, b in zip(sizes[:-1], sizes[1:])]
    # half-integer biases keep every sum exact in float32, so both sides are exact
    biases = [rng.integers(-16, 16, size=b) / 2.0 for b in sizes[1:]]
    if per_neuron:
        thresholds = [rng.uniform(30, 90, size=n).astype(np.float32) for n in sizes[1:-1]]
        betas = [rng.uniform(0.5, 1.0, size=n).astype(np.float32) for n in sizes[1:-1]] + [np.float32(0.9)]
    else:
        thresholds = [np.float32(60.0), np.float32(45.0)]
        betas = [np.float32(0.8), np.float32(0.7), np.float32(0.9)]  # leaky readout
    T = 16
    raster = (rng.random((T, sizes[0])) < 0.5).astype(np.float32)
    model = build_model(weights, thresholds, env_id="CartPole-v0", feature_scale=[1.0] * 4, T_sim=T,
                        betas=betas, biases=biases, resets=[reset, reset, "none"], reset_delay=reset_delay,
                        generator="poisson")
    res = emulator(model, engine).infer(raster, record=("spikes", "output_trace"))
    ref_trace, ref_spikes = snntorch_reference(weights, biases, thresholds + [np.float32(1.0)], betas, reset,
                                               reset_delay, raster)
    scale = float(np.abs(ref_trace).max())
    assert scale > 0
    np.testing.assert_allclose(res.output_trace, ref_trace, rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(res.output, ref_trace[-1], rtol=0, atol=1e-5 * scale)
    for k, ref in enumerate(ref_spikes):
        np.testing.assert_array_equal(res.spikes[k + 1], ref)
        assert 0 < ref.sum() < ref.size  # the comparison exercises both spiking and silence
    np.testing.assert_array_equal(res.spikes[0], raster.astype(np.uint8))


@pytest.mark.parametrize("engine", ENGINES)
def test_snntorch_reset_delay_false_undo_path(engine):
    # a large input leaves v > theta after the subtraction, so the next tick has r = 1 and s = 0:
    # snnTorch's do_reset = s - r = -1 adds theta back, and v (70, 55, 47.5, ...) stays above theta
    # without spiking, because its spike test sees beta*v + I - theta
    weights = [np.array([[100, 20]], np.int8), np.array([[1]], np.int8)]
    raster = np.zeros((6, 2), np.float32)
    raster[0, 0] = 1
    raster[1:, 1] = 1
    model = build_model(weights, [30.0], env_id="CartPole-v0", feature_scale=[1.0], T_sim=6, betas=[0.5, 1.0],
                        reset_delay=False, generator="poisson")
    res = emulator(model, engine).infer(raster, record=("spikes", "output_trace"))
    ref_trace, ref_spikes = snntorch_reference(weights, [None, None], [np.float32(30), np.float32(1)],
                                               [np.float32(0.5), np.float32(1.0)], "subtract", False, raster)
    np.testing.assert_array_equal(ref_spikes[0][:, 0], [1, 0, 0, 0, 0, 0])  # the case is what it claims
    np.testing.assert_array_equal(res.spikes[1], ref_spikes[0])
    np.testing.assert_array_equal(res.output_trace, ref_trace)


@pytest.mark.parametrize("engine", ENGINES)
def test_snntorch_mode_matches_project_dsqn(engine):
    cfg = DSQNConfig(env_id="CartPole-v0", layer_sizes=[8, 32, 32, 2], T_sim=10, beta=0.8, threshold=50.0,
                     beta_out=0.95, feature_scale=[1.0] * 4)
    net = DSQN(cfg)
    rng = np.random.default_rng(3)
    weights = [rng.integers(-40, 60, size=fc.weight.shape).astype(np.int8) for fc in net.fcs]
    with torch.no_grad():
        for fc, w in zip(net.fcs, weights):
            fc.weight.copy_(torch.tensor(w, dtype=torch.float32))
    raster = (rng.random((4, 10, 8)) < 0.6).astype(np.float32)
    with torch.no_grad():
        q, rec = net(torch.tensor(raster), record=True)
    model = build_model(weights, [50.0, 50.0], env_id="CartPole-v0", feature_scale=[1.0] * 4, T_sim=10,
                        betas=[0.8, 0.8, 0.95], generator="poisson")
    res = emulator(model, engine).infer_batch(raster, record=("spikes",))
    np.testing.assert_allclose(res.output, q.numpy(), rtol=0, atol=1e-5 * float(q.abs().max()))
    for k in range(2):
        np.testing.assert_array_equal(res.spikes[k + 1], rec["spikes"][k].numpy().astype(np.uint8))


# ----------------------------------------------------------------------------- hand-worked ticks
def tiny_model(mode, reset="subtract", reset_delay=True, beta_out=1.0, T=4):
    """1 input -> 1 hidden (w=3, theta=5, beta=0.5) -> 1 readout (w=2)."""
    return build_model([np.array([[3]], np.int8), np.array([[2]], np.int8)], [5.0], env_id="CartPole-v0",
                       feature_scale=[1.0], T_sim=T, betas=[0.5, beta_out], resets=[reset, "none"],
                       timing_mode=mode, reset_delay=reset_delay, generator="poisson")


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("reset_delay", [True, False])
def test_snntorch_mode_by_hand(engine, reset_delay):
    # hidden v: 3, 4.5, 5.25 (spike), then reset_delay: 0.5*5.25+3-5 = 0.625; no delay: 0.125+3 = 3.125
    res = emulator(tiny_model("snntorch", reset_delay=reset_delay, beta_out=0.5), engine).infer(
        {0: [0, 1, 2, 3]}, record=("spikes", "output_trace"))
    np.testing.assert_array_equal(res.spikes[1][:, 0], [0, 0, 1, 0])
    np.testing.assert_array_equal(res.output_trace[:, 0], [0, 0, 2, 1])


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("reset", ["subtract", "zero"])
def test_spinnaker2_mode_by_hand(engine, reset):
    # input spikes at 0,1,2 arrive at 1,2,3: v = 3, 4.5, 5.25 -> spike at tick 3, reset at once
    # (subtract: 0.25, zero: 0); the spike reaches the readout at tick 4 = T_sim + 2 - 1, the last tick.
    model = tiny_model("spinnaker2", reset=reset, T=3)
    res = emulator(model, engine).infer({0: [0, 1, 2]}, record=("spikes", "output_trace"))
    assert res.output_trace.shape == (5, 1)  # T_sim + n_layers ticks
    np.testing.assert_array_equal(res.spikes[0][:, 0], [1, 1, 1, 0, 0])
    np.testing.assert_array_equal(res.spikes[1][:, 0], [0, 0, 0, 1, 0])
    np.testing.assert_array_equal(res.output_trace[:, 0], [0, 0, 0, 0, 2])
    assert res.counts.spikes_per_layer == [3, 1]
    # events: 3 input spikes x 1 target (arriving at ticks 1-3) + 1 hidden spike x 1 target (at tick 4)
    assert res.counts.synaptic_events == 4
    assert res.counts.neuron_updates == 2 * 5


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("reset,spike_ticks,trace", [
    # integrator (beta 1), w = 3, theta = 4.5; input ticks 0-5 arrive at 1-6
    ("subtract", [2, 4, 5], [0, 0, 0, 2, 2, 4, 6, 6]),  # v: 3, 6->1.5, 4.5, 7.5->3, 6->1.5, 4.5
    ("zero", [2, 4, 6], [0, 0, 0, 2, 2, 4, 4, 6]),      # v: 3, 6->0, 3, 6->0, 3, 6->0
])
def test_spinnaker2_reset_kinds_by_hand(engine, reset, spike_ticks, trace):
    model = build_model([np.array([[3]], np.int8), np.array([[2]], np.int8)], [4.5], env_id="CartPole-v0",
                        feature_scale=[1.0], T_sim=6, betas=[1.0, 1.0], resets=[reset, "none"],
                        timing_mode="spinnaker2", generator="poisson")
    res = emulator(model, engine).infer({0: [0, 1, 2, 3, 4, 5]}, record=("spikes", "output_trace"))
    assert np.flatnonzero(res.spikes[1][:, 0]).tolist() == spike_ticks
    np.testing.assert_array_equal(res.output_trace[:, 0], trace)


@pytest.mark.parametrize("engine", ENGINES)
def test_spinnaker2_mode_adds_one_tick_per_hop(engine):
    sizes = (2, 4, 4, 4, 2)
    strong = [np.full((b, a), 100, np.int8) for a, b in zip(sizes[:-1], sizes[1:])]
    spikes = {0: [0]}
    first = {}
    for mode in ("snntorch", "spinnaker2"):
        model = build_model(strong, [50.0] * 3, env_id="CartPole-v0", feature_scale=[1.0], T_sim=6,
                            timing_mode=mode, generator="poisson")
        res = emulator(model, engine).infer(spikes, record=("spikes", "output_trace"))
        first[mode] = [int(np.flatnonzero(s.any(axis=1))[0]) for s in res.spikes]
        first[mode].append(int(np.flatnonzero(res.output_trace.any(axis=1))[0]))
    assert first["snntorch"] == [0, 0, 0, 0, 0]
    assert first["spinnaker2"] == [0, 1, 2, 3, 4]  # input spike at 0 reaches the readout n_layers ticks later


# ----------------------------------------------------------------------------- input forms, batch
@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("mode", ["snntorch", "spinnaker2"])
def test_spike_lists_and_raster_agree(engine, mode):
    model = random_model(timing_mode=mode, generator="poisson", seed=4)
    backend = emulator(model, engine)
    raster = (np.random.default_rng(1).random((10, 8)) < 0.4).astype(np.float32)
    a = backend.infer(raster, record=("spikes", "output_trace"))
    b = backend.infer(raster_to_spike_lists(raster), record=("spikes", "output_trace"))
    np.testing.assert_array_equal(a.output, b.output)
    np.testing.assert_array_equal(a.output_trace, b.output_trace)
    for x, y in zip(a.spikes, b.spikes):
        np.testing.assert_array_equal(x, y)
    assert a.counts == b.counts


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("mode", ["snntorch", "spinnaker2"])
@pytest.mark.parametrize("generator", ["poisson", "current"])
def test_batch_equals_single_calls(engine, mode, generator):
    model = random_model(timing_mode=mode, generator=generator, seed=5)
    backend = emulator(model, engine)
    rng = np.random.default_rng(2)
    rasters = rng.random((7, 10, 8)).astype(np.float32)
    if generator == "poisson":
        rasters = (rasters < 0.5).astype(np.float32)
    batch = backend.infer_batch(rasters, record=("spikes", "output_trace"))
    for b in range(7):
        one = backend.infer(rasters[b], record=("spikes", "output_trace"))
        np.testing.assert_array_equal(batch.output[b], one.output)
        assert batch.actions[b] == one.action
        assert batch.counts[b] == one.counts
        np.testing.assert_array_equal(batch.output_trace[b], one.output_trace)
        for k in range(len(one.spikes)):
            np.testing.assert_array_equal(batch.spikes[k][b], one.spikes[k])


# ----------------------------------------------------------------------------- counts and probes
@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("mode", ["snntorch", "spinnaker2"])
def test_op_counts_follow_recorded_spikes(engine, mode):
    model = random_model(sizes=(8, 16, 12, 2), timing_mode=mode, generator="poisson", seed=6)
    res = emulator(model, engine).infer((np.random.default_rng(0).random((10, 8)) < 0.5).astype(np.float32),
                                        record=("spikes",))
    fan_out = [16, 12, 2]
    ticks = 10 if mode == "snntorch" else 13
    arriving = [s if mode == "snntorch" else s[:-1] for s in res.spikes]  # spinnaker2: one tick to arrive
    assert res.counts.synaptic_events == sum(int(a.sum()) * f for a, f in zip(arriving, fan_out))
    assert res.counts.neuron_updates == (16 + 12 + 2) * ticks
    assert res.counts.spikes_per_layer == [int(s.sum()) for s in res.spikes]
    kinds = [e.kind for e in res.energy]
    assert kinds == ["modelled", "modelled", "unavailable"]
    expected = spinnaker2_model_energy(res.counts.synaptic_events, res.counts.neuron_updates, ticks * 1e-3)
    assert res.energy[0].value == pytest.approx(expected[0].value)
    # paper-calibrated: 0.334 W over the paper's duration, 10 ms host round trip + T_sim x 1 ms
    assert res.energy[1].value == pytest.approx(0.334 * (0.010 + 10 * 1e-3))
    assert res.latency_s > 0


@pytest.mark.parametrize("engine", ENGINES)
def test_batch_energy_covers_the_whole_batch(engine):
    model = random_model(timing_mode="spinnaker2", generator="poisson", seed=3)
    rasters = (np.random.default_rng(4).random((6, 10, 8)) < 0.5).astype(np.float32)
    res = emulator(model, engine).infer_batch(rasters)
    events = sum(c.synaptic_events for c in res.counts)
    updates = sum(c.neuron_updates for c in res.counts)
    assert updates == 6 * (16 + 16 + 2) * 13
    expected = spinnaker2_model_energy(events, updates, 6 * 13 * 1e-3)
    assert len(res.energy) == 3
    assert res.energy[0].value == pytest.approx(expected[0].value)
    assert res.energy[1].value == pytest.approx(0.334 * 6 * (0.010 + 10 * 1e-3))  # six paper-length inferences
    assert res.energy[2].kind == "unavailable" and res.energy[2].value is None


@pytest.mark.parametrize("engine", ENGINES)
def test_analog_input_counts_dense_macs(engine):
    model = random_model(generator="current", seed=8)
    raster = np.zeros((10, 8), np.float32)
    raster[2, 3] = 0.25
    raster[5, 0] = 0.75
    res = emulator(model, engine).infer(raster, record=("spikes",))
    hidden_events = sum(int(s.sum()) for s in res.spikes[1:2]) * 16 + int(res.spikes[2].sum()) * 2
    assert res.counts.synaptic_events == 2 * 16 + hidden_events
    assert res.counts.spikes_per_layer[0] == 2


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("engine", ENGINES)
def test_bad_input_is_refused_before_running(engine):
    backend = emulator(random_model(generator="poisson"), engine)
    with pytest.raises(SpikeInputError, match="out of range"):
        backend.infer({8: [1]})
    with pytest.raises(SpikeInputError, match="outside the window"):
        backend.infer({0: [10]})
    with pytest.raises(SpikeInputError, match="shape"):
        backend.infer(np.zeros((9, 8), np.float32))
    with pytest.raises(SpikeInputError, match="0 and 1"):
        backend.infer(np.full((10, 8), 0.5, np.float32))
    with pytest.raises(SpikeInputError, match="NaN"):
        backend.infer(np.full((10, 8), np.nan, np.float32))
    with pytest.raises(SpikeInputError, match="shape"):
        backend.infer_batch(np.zeros((3, 10, 7), np.float32))
    with pytest.raises(ValueError, match="cannot record"):
        backend.infer({}, record=("voltage",))


def test_too_large_model_is_unsupported():
    big = random_model(sizes=(8, MAX_NEURONS_PER_LAYER + 1, 2))
    with pytest.raises(UnsupportedModel, match="exceed the limit"):
        EmulatorBackend(engine="numpy").prepare(big)


def test_beta_above_one_is_unsupported():
    model = random_model(betas=[0.8, 1.5, 1.0])
    with pytest.raises(UnsupportedModel, match=r"layer 1: beta outside \[0, 1\]"):
        EmulatorBackend(engine="numpy").prepare(model)


def test_spiking_readout_is_unsupported():
    model = random_model()
    model.layers[-1].meta.spiking = True
    with pytest.raises(UnsupportedModel, match="non-spiking readout"):
        EmulatorBackend(engine="numpy").prepare(model)


@pytest.mark.parametrize("engine", ENGINES)
def test_non_numeric_raster_is_refused(engine):
    backend = emulator(random_model(), engine)
    with pytest.raises(SpikeInputError, match="dtype"):
        backend.infer(np.full((10, 8), "1"))


def test_unknown_engine_is_refused():
    with pytest.raises(ValueError, match="unknown emulator engine"):
        EmulatorBackend(engine="fortran")
