"""Torch baseline backend on the CPU: conformance, batching, probes, input checks."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import random_model

from dsqn_backends.torch_backend import TorchBackend
from dsqn_sdk.backend import UnsupportedModel
from dsqn_sdk.conformance import run_conformance
from dsqn_sdk.energy import EnergyCounter
from dsqn_sdk.spikes import SpikeInputError


def test_passes_every_conformance_case_on_cpu_with_float_tol():
    report = run_conformance(TorchBackend(device="cpu"))
    assert report.tolerance_class == "float_tol"
    assert report.passed and report.counts["skip"] == 0, [r for r in report.results if not r.passed]


def test_does_not_import_the_emulator():
    code = ("import sys, numpy as np\n"
            "sys.path.insert(0, 'tests')\n"
            "from conftest import random_model\n"
            "from dsqn_backends.torch_backend import TorchBackend\n"
            "b = TorchBackend(device='cpu'); b.prepare(random_model()); b.infer({0: [1, 2]})\n"
            "print(sorted(m for m in sys.modules if m.startswith('dsqn_backends')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['dsqn_backends', 'dsqn_backends.torch_backend']"


@pytest.mark.parametrize("mode", ["snntorch", "spinnaker2"])
def test_batch_equals_single_inferences(mode):
    model = random_model(timing_mode=mode, seed=4)
    be = TorchBackend(device="cpu")
    be.prepare(model)
    x = (np.random.default_rng(0).random((5, 10, 8)) < 0.4).astype(np.float32)
    batch = be.infer_batch(x, record=("spikes", "output_trace"))
    ticks = 10 if mode == "snntorch" else 13
    assert batch.output.shape == (5, 2) and batch.output_trace.shape == (5, ticks, 2)
    assert [s.shape for s in batch.spikes] == [(5, ticks, 8), (5, ticks, 16), (5, ticks, 16)]
    for b in range(5):
        one = be.infer(x[b], record=("spikes",))
        np.testing.assert_array_equal(one.output, batch.output[b])
        assert one.action == batch.actions[b]
        assert one.counts == batch.counts[b]
        assert all(np.array_equal(s, bs[b]) for s, bs in zip(one.spikes, batch.spikes))


@pytest.mark.parametrize("mode", ["snntorch", "spinnaker2"])
@pytest.mark.parametrize("reset_delay", [True, False])
def test_hidden_layer_without_reset_matches_the_emulator(mode, reset_delay):
    """Not in the vectors (the spec's cases use 'none' on the readout only): a spot check."""
    from dsqn_backends.emulator import EmulatorBackend

    model = random_model(timing_mode=mode, reset_delay=reset_delay, resets=["none", "zero", "none"], seed=8)
    x = (np.random.default_rng(3).random((4, 10, 8)) < 0.5).astype(np.float32)
    ref, be = EmulatorBackend(), TorchBackend(device="cpu")
    ref.prepare(model)
    be.prepare(model)
    a, b = ref.infer_batch(x, record=("spikes",)), be.infer_batch(x, record=("spikes",))
    np.testing.assert_allclose(b.output, a.output, rtol=1e-6)
    assert all(np.array_equal(p, q) for p, q in zip(a.spikes, b.spikes))
    assert a.spikes[1].any()


def test_counts_follow_spikes_and_fan_out():
    model = random_model(seed=5)
    be = TorchBackend(device="cpu")
    be.prepare(model)
    res = be.infer({0: [0, 1], 5: [3]}, record=("spikes",))
    spikes = [int(s.sum()) for s in res.spikes]
    assert res.counts.spikes_per_layer == spikes and spikes[0] == 3
    assert res.counts.synaptic_events == spikes[0] * 16 + spikes[1] * 16 + spikes[2] * 2
    assert res.counts.neuron_updates == (16 + 16 + 2) * 10


def test_single_inference_energy_is_refused_not_zero():
    be = TorchBackend(device="cpu")
    be.prepare(random_model())
    res = be.infer({0: [1]})
    assert len(res.energy) == 1 and res.energy[0].kind == "unavailable" and res.energy[0].value is None
    assert res.energy[0].source  # the reason: no powercap here, or a window far below the minimum
    assert res.latency_s > 0


class TickingCounter(EnergyCounter):
    """A counter whose reads are 3 J apart, with a 0 s update period (so no window minimum from it)."""

    name = method = "ticking"
    update_period_s = 0.0

    def __init__(self):
        self.j = 0.0

    def availability(self):
        return True, ""

    def read(self):
        self.j += 3.0
        return self.j

    def joules_between(self, a, b):
        return b - a


def test_energy_is_measured_over_a_window_that_is_long_enough(monkeypatch):
    import dsqn_backends.torch_backend as tb
    from dsqn_sdk.energy import EnergyWindow

    clock = iter(range(0, 10**12, 2 * 10**9))  # every clock read is 2 s after the previous one
    monkeypatch.setattr(tb, "EnergyWindow", lambda counter: EnergyWindow(counter, clock_ns=lambda: next(clock)))
    be = TorchBackend(device="cpu", energy_counter=TickingCounter())
    be.prepare(random_model())
    est = be.infer_batch(np.zeros((3, 10, 8), np.float32)).energy[0]
    assert est.kind == "measured" and est.value == 3.0 and "ticking" in est.source


def test_rejects_bad_input_and_oversized_models():
    be = TorchBackend(device="cpu")
    be.prepare(random_model())
    with pytest.raises(SpikeInputError, match="other than 0 and 1"):
        be.infer(np.full((10, 8), 2.0, np.float32))
    with pytest.raises(SpikeInputError, match="out of range"):
        be.infer({8: [0]})
    with pytest.raises(SpikeInputError, match="expected"):
        be.infer_batch(np.zeros((2, 9, 8), np.float32))
    with pytest.raises(UnsupportedModel, match="exceed the limit"):
        TorchBackend(device="cpu").prepare(random_model(sizes=(8, 5000, 2), thresholds=[60.0]))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device here")
def test_cuda_matches_cpu():
    model = random_model(seed=6, generator="current")
    x = np.random.default_rng(1).random((4, 10, 8)).astype(np.float32)
    outs = []
    for dev in ("cpu", "cuda"):
        be = TorchBackend(device=dev)
        be.prepare(model)
        outs.append(be.infer_batch(x).output)
    np.testing.assert_allclose(outs[0], outs[1], rtol=1e-5, atol=1e-3)
