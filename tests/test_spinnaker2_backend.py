"""SpiNNaker2 backend: unavailable here with the install hint; end to end on the py-spinnaker2 double."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

import fake_spinnaker2
from conftest import random_model
from dsqn_sdk.backend import BackendUnavailable, UnsupportedModel
from dsqn_sdk.conformance import run_conformance
from dsqn_sdk.energy import spinnaker2_model_energy
from dsqn_sdk.registry import get_backend, list_backends

REAL_PACKAGE = importlib.util.find_spec("spinnaker2") is not None
HINT = ("py-spinnaker2 is not installed; it is not on PyPI: "
        "pip install spinnaker2@git+https://gitlab.com/spinnaker2/py-spinnaker2.git")


@pytest.fixture
def fake(monkeypatch):
    return fake_spinnaker2.install(monkeypatch)


def s2_model(**kw):
    kw.setdefault("timing_mode", "spinnaker2")
    return random_model(**kw)


@pytest.mark.skipif(REAL_PACKAGE, reason="py-spinnaker2 is installed here")
def test_unavailable_without_py_spinnaker2_with_the_install_hint():
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    assert SpiNNaker2Backend.availability() == (False, HINT)
    info = {i.name: i for i in list_backends()}["spinnaker2"]
    assert not info.available and info.reason == HINT
    with pytest.raises(BackendUnavailable, match="py-spinnaker2 is not installed"):
        get_backend("spinnaker2")
    with pytest.raises(BackendUnavailable, match="py-spinnaker2 is not installed"):
        SpiNNaker2Backend().prepare(s2_model())


def test_passes_the_spinnaker2_conformance_cases_on_the_double(fake):
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    report = run_conformance(SpiNNaker2Backend())
    ran = [r for r in report.results if r.status != "skip"]
    assert report.passed and report.tolerance_class == "float_tol"
    assert {r.name for r in ran} >= {"s2_subtract_scalar", "s2_zero", "s2_threshold_equality", "s2_deep_hops",
                                     "cartpole_spinnaker2", "s2_per_neuron_threshold_bias"}
    skipped = {r.name: r.detail for r in report.results if r.status == "skip"}
    assert "timing mode 'snntorch'" in skipped["snn_zero"]
    assert "generator 'current'" in skipped["s2_current_input"]


def test_network_mapping_follows_the_documented_api(fake):
    from dsqn_backends.spinnaker2 import NON_SPIKING_THRESHOLD, SpiNNaker2Backend

    rng = np.random.default_rng(1)
    bias = [rng.uniform(-2, 2, 16).astype(np.float32), None, np.array([0.5, -0.5], np.float32)]
    model = s2_model(biases=bias, resets=["subtract", "zero", "none"], T_sim=7)
    be = SpiNNaker2Backend()
    be.prepare(model)
    net = be._net
    models = [p.neuron_model for p in net.populations]
    assert models == ["spike_list", "lif_no_delay", "lif_no_delay", "lif_no_delay"]
    h1, h2, out = net.populations[1:]
    assert h1.params["reset"] == "reset_by_subtraction" and h2.params["reset"] == "reset_to_v_reset"
    np.testing.assert_array_equal(h1.params["i_offset"], bias[0])
    np.testing.assert_array_equal(h2.params["i_offset"], np.zeros(16, np.float32))
    np.testing.assert_array_equal(h1.params["alpha_decay"], np.full(16, 0.8, np.float32))
    assert np.all(out.params["threshold"] == NON_SPIKING_THRESHOLD) and out.record == ["v"]
    for proj, layer in zip(net.projections, model.layers):
        w = np.zeros_like(layer.weight, dtype=np.int64)
        for i, j, weight, delay in proj.connections:
            assert isinstance(weight, int) and weight != 0 and delay == 0
            w[j, i] = weight
        np.testing.assert_array_equal(w, layer.weight)


def test_runs_t_sim_plus_one_tick_per_hop_and_spike_lists_equal_rasters(fake):
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    model = s2_model(sizes=(6, 10, 10, 10, 3), thresholds=[50.3, 49.7, 50.3], T_sim=5)
    be = SpiNNaker2Backend()
    be.prepare(model)
    raster = (np.random.default_rng(2).random((5, 6)) < 0.5).astype(np.float32)
    a = be.infer(raster, record=("spikes", "output_trace"))
    b = be.infer({i: np.flatnonzero(raster[:, i]).tolist() for i in range(6)}, record=("spikes", "output_trace"))
    assert a.output_trace.shape == (5 + 4, 3)
    assert all(s.shape[0] == 9 for s in a.spikes)
    np.testing.assert_array_equal(a.output, b.output)
    assert all(np.array_equal(x, y) for x, y in zip(a.spikes, b.spikes))
    # a spike of hidden layer 3 can first reach the readout at tick 4 (input t=0 -> h1 t=1 -> h2 t=2 -> h3 t=3)
    assert np.all(a.output_trace[:4] == 0)
    assert fake_spinnaker2.Brian2Backend.runs == 2


def test_energy_is_modelled_plus_an_unavailable_measurement(fake):
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    model = s2_model(T_sim=10)
    be = SpiNNaker2Backend()
    be.prepare(model)
    res = be.infer({0: [0, 3, 5], 3: [1, 2]}, record=())
    ticks = 10 + 3
    assert res.spikes is None and res.output_trace is None
    assert res.counts.spikes_per_layer[0] == 5 and res.counts.neuron_updates == (16 + 16 + 2) * ticks
    expected = spinnaker2_model_energy(res.counts.synaptic_events, res.counts.neuron_updates, ticks * 1e-3)
    assert res.energy[0].value == expected[0].value
    assert res.energy[1].value == pytest.approx(0.334 * (0.010 + 10 * 1e-3))  # paper: host 10 ms + T_sim x tick
    assert res.energy[2].kind == "unavailable" and res.energy[2].value is None
    assert res.latency_s > 0


def test_hardware_path_creates_one_chip_per_run(fake):
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    be = SpiNNaker2Backend(eth_ip="192.168.1.2")
    be.prepare(s2_model())
    for _ in range(3):
        be.infer({0: [1]})
    assert fake_spinnaker2.SpiNNaker2Chip.created == 3


@pytest.mark.parametrize("kw, message", [
    (dict(timing_mode="snntorch"), "timing mode 'snntorch' not supported"),
    (dict(generator="current"), "generator 'current' not supported"),
    (dict(sizes=(8, 40_000, 2), thresholds=[60.0]), "processing elements"),
    (dict(resets=["none", "subtract", "none"]), "reset 'none' on a spiking layer"),
])
def test_rejects_what_the_chip_cannot_run_before_running(fake, kw, message):
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    with pytest.raises(UnsupportedModel, match=message):
        SpiNNaker2Backend().prepare(s2_model(**kw))
    assert fake_spinnaker2.Brian2Backend.runs == 0


def test_rejects_weight_minus_128(fake):
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    model = s2_model()
    model.layers[0].weight[0, 0] = -128
    with pytest.raises(UnsupportedModel, match=r"weights outside \[-127, 127\]"):
        SpiNNaker2Backend().prepare(model)


def test_bad_spike_lists_are_rejected_before_the_run(fake):
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend
    from dsqn_sdk.spikes import SpikeInputError

    be = SpiNNaker2Backend()
    be.prepare(s2_model())
    with pytest.raises(SpikeInputError, match="out of range"):
        be.infer({99: [1]})
    with pytest.raises(SpikeInputError, match="outside the window"):
        be.infer({0: [10]})
    assert fake_spinnaker2.Brian2Backend.runs == 0
