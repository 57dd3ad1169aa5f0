"""An example dsqn-sdk backend: the .qsnn neuron dynamics in a plain per-tick NumPy loop.

Written only against dsqn-sdk's public API. The neurons themselves are the SDK's step functions
(:mod:`dsqn_sdk.neurons`; normative: spec/qsnn-format.md, "Neuron dynamics"), which every engine
of the SDK wraps; what this module adds is the wiring of a tick:

* ``snntorch`` mode, T_sim ticks, all layers in the same tick; snnTorch
  ``Leaky`` order: the reset flag comes from the membrane stored at the end
  of the previous tick; ``reset_delay=False`` also resets in the spiking tick;
* ``spinnaker2`` mode (py-spinnaker2 ``lif_no_delay``), T_sim + n_layers
  ticks: a spike (input included) reaches the next layer one tick later,
  reset is immediate;
* current into layer k = int8 weights @ incoming spikes (or analog input)
  + bias; threshold test strictly ``>``; the readout never spikes nor resets.
"""

from __future__ import annotations

import time
from collections.abc import Collection

import numpy as np

from dsqn_sdk.backend import Backend, Capabilities, InferResult, OpCounts, check_record
from dsqn_sdk.decoding import decode_action
from dsqn_sdk.encoding import raster_rule
from dsqn_sdk.energy import EnergyEstimate
from dsqn_sdk.format.model import GENERATORS, QSNNModel
from dsqn_sdk.neurons import lif_step_snntorch, lif_step_spinnaker2, readout_step
from dsqn_sdk.spikes import InputLike, SpikeInputError, as_raster

__version__ = "0.1.0"


class ExampleBackend(Backend):
    """Pure-NumPy reference loop; slow but short enough to read in one sitting."""

    name = "example"
    description = "example third-party backend (plain NumPy loop, both timing modes)"
    conformance_tolerance = "float_tol"

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities(timing_modes=frozenset({"snntorch", "spinnaker2"}),
                            generators=frozenset(GENERATORS),
                            max_neurons_per_layer=4096)

    def _prepare(self, model: QSNNModel) -> None:
        timing = model.metadata.timing
        self.mode, self.reset_delay, self.T = timing.mode, timing.reset_delay, timing.T_sim
        self.analog = raster_rule(model.metadata.encoding.generator).analog
        self.layers = []
        for k, layer in enumerate(model.layers):
            n = layer.n_out
            self.layers.append(dict(
                w=layer.weight.astype(np.float32),
                thr=np.broadcast_to(layer.threshold, (n,)).astype(np.float32),
                beta=np.broadcast_to(layer.beta, (n,)).astype(np.float32),
                bias=None if layer.bias is None else layer.bias.astype(np.float32),
                reset="none" if k == len(model.layers) - 1 else layer.meta.reset))
        self.ticks = self.T if self.mode == "snntorch" else self.T + len(self.layers)

    def infer(self, spikes: InputLike, *, record: Collection[str] = ()) -> InferResult:
        rec = check_record(record)
        x = as_raster(spikes, self.layers[0]["w"].shape[1], self.T)
        if not self.analog and not np.all((x == 0) | (x == 1)):
            raise SpikeInputError("raster holds values other than 0 and 1 for a spiking input encoding")
        t0 = time.perf_counter_ns()
        output, layer_spikes, trace = self._run(x)
        latency = (time.perf_counter_ns() - t0) * 1e-9
        n_spk = [int(np.count_nonzero(s)) for s in layer_spikes]
        fan_out = [layer["w"].shape[0] for layer in self.layers]
        counts = OpCounts(synaptic_events=sum(c * f for c, f in zip(n_spk, fan_out)),
                          neuron_updates=sum(fan_out) * self.ticks, spikes_per_layer=n_spk)
        return InferResult(
            output=output, action=decode_action(output), counts=counts, latency_s=latency,
            energy=[EnergyEstimate.unavailable("none", "the example backend measures and models no energy")],
            spikes=[(s != 0).astype(np.uint8) for s in layer_spikes] if "spikes" in rec else None,
            output_trace=trace if "output_trace" in rec else None)

    def _run(self, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
        L = len(self.layers)
        v = [np.zeros(layer["w"].shape[0], np.float32) for layer in self.layers]
        spikes = [np.zeros((self.ticks, x.shape[1]), np.float32)]
        spikes[0][: self.T] = x
        spikes += [np.zeros((self.ticks, layer["w"].shape[0]), np.float32) for layer in self.layers[:-1]]
        trace = np.zeros((self.ticks, self.layers[-1]["w"].shape[0]), np.float32)
        for t in range(self.ticks):
            for k, p in enumerate(self.layers):
                if self.mode == "snntorch":
                    incoming = spikes[k][t]
                else:  # what layer k-1 (or the input) sent one tick earlier
                    incoming = spikes[k][t - 1] if t >= 1 else np.zeros_like(spikes[k][0])
                cur = p["w"] @ incoming
                if p["bias"] is not None:
                    cur = cur + p["bias"]
                if k == L - 1:
                    v[k] = readout_step(v[k], cur, p["beta"])
                elif self.mode == "snntorch":
                    v[k], spikes[k + 1][t] = lif_step_snntorch(v[k], cur, p["thr"], p["beta"], p["reset"],
                                                               self.reset_delay)
                else:
                    v[k], spikes[k + 1][t] = lif_step_spinnaker2(v[k], cur, p["thr"], p["beta"], p["reset"])
            trace[t] = v[-1]
        return v[-1].copy(), spikes, trace
