"""SpiNNaker2 backend through py-spinnaker2 (the ``spinnaker2`` package; not on PyPI).

Install: ``pip install spinnaker2@git+https://gitlab.com/spinnaker2/py-spinnaker2.git``
(real hardware also needs the access-gated ``s2-sim2lab-app``). Without the
package the backend is listed as unavailable with that instruction, and
nothing here imports it until a network is built.

Mapping of a .qsnn model (spinnaker2 timing mode only), written against the
API notes in the project's py-spinnaker2 reference (populations, projections,
``hw.run``, ``get_spikes``/``get_voltages``, ``net.reset``):

* input: one ``spike_list`` population, ``params = {index: [ticks]}``;
* every layer: one ``lif_no_delay`` population with per-neuron
  ``threshold`` (theta_q), ``alpha_decay`` (beta), ``i_offset`` (bias, 0 when
  absent), ``v_init`` 0, ``v_reset`` 0 and ``reset`` =
  ``reset_by_subtraction`` | ``reset_to_v_reset``;
* the readout is a ``lif_no_delay`` population with a threshold far above any
  reachable potential (``lif_no_delay`` has no 'no reset' option), recorded
  with ``"v"``; its final potential is the last entry of ``get_voltages()``;
* projections: ``[pre, post, int weight, 0]`` for every nonzero weight
  (weights must lie in [-127, 127]);
* a run lasts T_sim + n_layers ticks (one tick per hop, input included), at
  ``sys_tick_in_s`` = the model's tick duration unless overridden.

What is UNCONFIRMED (no py-spinnaker2 source was available; see
spec/qsnn-format.md "Neuron dynamics"): that a ``spike_list`` spike at tick t
reaches ``lif_no_delay`` neurons at t + 1 (inferred from the NIR examples'
``timesteps = T + 1`` and one-step shift); the update order within a tick
(decay, add i_offset and arriving weights, strict ``v > threshold``, then
reset); that ``get_voltages()`` holds the post-reset potential of every
tick; that ``reset_to_v_reset`` uses ``v_reset``; the default of
``set_max_atoms_per_core`` (about 250 for lif models); float weights being
rounded (we pass ints, so this does not matter); the board power API.

Probes: latency is ``perf_counter_ns`` around the whole call (network
update, mapping, load, run, readback: the host round trip dominates, ~s per
run on hardware). Energy: the two modelled SpiNNaker2 figures of
:func:`dsqn_sdk.energy.spinnaker2_model_energy` for the counted work over
the chip time (ticks x tick), plus a measured figure that is unavailable:
no board power API is used (py-spinnaker2's power recording is UNCONFIRMED).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Collection

import numpy as np

from dsqn_sdk.backend import Backend, BackendError, Capabilities, InferResult, OpCounts, check_record
from dsqn_sdk.decoding import decode_action
from dsqn_sdk.energy import EnergyEstimate, spinnaker2_model_energy
from dsqn_sdk.format.model import QSNNModel
from dsqn_sdk.spikes import InputLike, SpikeInputError, raster_to_spike_lists, validate_spike_lists

INSTALL_HINT = ("py-spinnaker2 is not installed; it is not on PyPI: "
                "pip install spinnaker2@git+https://gitlab.com/spinnaker2/py-spinnaker2.git")
WEIGHT_RANGE = (-127, 127)
"""lif_no_delay synapse weights (8-bit signed; s2_nir scales to [-127, 127]). Likely, not confirmed."""
MAX_ATOMS_PER_CORE = 250
"""Neurons per processing element for lif models (default cap seen in generated code). UNCONFIRMED."""
USABLE_PES = 148
"""Processing elements available to applications on one SpiNNaker2 chip (152 minus system PEs)."""
READOUT_ATOMS_PER_CORE = 16
"""Readout neurons per PE: voltage recording costs (1 + n) words per tick of the PE's SRAM."""
MAX_RECORD_WORDS = 16_000
"""Rough SRAM budget (words) for recordings per PE (~66 kB free of 128 kB). UNCONFIRMED estimate."""
NON_SPIKING_THRESHOLD = 1e9
"""Threshold that makes a lif_no_delay population non-spiking (used this way in the team's examples)."""
ENV_ETH_IP = "DSQN_SPINNAKER2_IP"


class SpiNNaker2Backend(Backend):
    """Runs a spinnaker2-mode .qsnn model on a SpiNNaker2 chip or py-spinnaker2's Brian2 simulator."""

    name = "spinnaker2"
    description = "SpiNNaker2 chip or its Brian2 simulator via py-spinnaker2 (spinnaker2 timing mode)"
    conformance_tolerance = "float_tol"

    def __init__(self, *, eth_ip: str | None = None, simulator: bool | None = None,
                 sys_tick_in_s: float | None = None, max_atoms_per_core: int = MAX_ATOMS_PER_CORE) -> None:
        """``eth_ip`` (or $DSQN_SPINNAKER2_IP) selects a chip; without one, or with ``simulator=True``,
        py-spinnaker2's ``brian2_sim.Brian2Backend`` runs the network."""
        self.eth_ip = eth_ip or os.environ.get(ENV_ETH_IP) or None
        self.simulator = (self.eth_ip is None) if simulator is None else simulator
        if not self.simulator and self.eth_ip is None:
            raise BackendError("spinnaker2 backend: hardware needs eth_ip= or $DSQN_SPINNAKER2_IP")
        self.sys_tick_in_s = sys_tick_in_s
        self.max_atoms_per_core = max_atoms_per_core
        self._net = None
        self._simulator_hw = None

    @classmethod
    def availability(cls) -> tuple[bool, str]:
        try:
            import spinnaker2  # noqa: F401
            from spinnaker2 import snn  # noqa: F401
        except ImportError:
            return False, INSTALL_HINT
        except Exception as exc:  # a broken install must not break `qsnn backends`
            return False, f"py-spinnaker2 failed to import: {type(exc).__name__}: {exc}"
        return True, ""

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities(
            timing_modes=frozenset({"spinnaker2"}), generators=frozenset({"poisson", "regular"}),
            batch=False, probes=frozenset({"latency", "energy-model"}),
            max_neurons_per_layer=USABLE_PES * self.max_atoms_per_core, weight_range=WEIGHT_RANGE,
            deterministic=True)

    def check(self, model: QSNNModel) -> list[str]:
        problems = super().check(model)
        n = len(model.layers)
        pes = math.ceil(model.input_size / self.max_atoms_per_core)
        for k, layer in enumerate(model.layers):
            if (k == n - 1) == layer.meta.spiking:
                problems.append(f"layer {k}: only the last layer is the non-spiking readout")
            if k < n - 1 and layer.meta.reset == "none":
                problems.append(f"layer {k}: reset 'none' on a spiking layer (lif_no_delay resets by "
                                "subtraction or to v_reset)")
            per_core = READOUT_ATOMS_PER_CORE if k == n - 1 else self.max_atoms_per_core
            pes += math.ceil(layer.n_out / per_core)
        if pes > USABLE_PES:
            problems.append(f"needs {pes} processing elements at {self.max_atoms_per_core} neurons per core; "
                            f"one chip has {USABLE_PES}")
        ticks = model.T_sim + n
        if ticks * (1 + READOUT_ATOMS_PER_CORE) > MAX_RECORD_WORDS:
            problems.append(f"{ticks} ticks of readout voltage recording exceed a PE's SRAM budget")
        readout = model.layers[-1]
        bias = np.abs(readout.bias) if readout.bias is not None else 0.0
        bound = float(np.max(ticks * (np.abs(readout.weight.astype(np.float64)).sum(axis=1) + bias), initial=0.0))
        if bound >= NON_SPIKING_THRESHOLD:
            problems.append(f"readout potential could reach {bound:.3g}, above the non-spiking threshold "
                            f"{NON_SPIKING_THRESHOLD:g}")
        return problems

    # ---------------------------------------------------------------- network
    def _prepare(self, model: QSNNModel) -> None:
        from spinnaker2 import snn

        n = len(model.layers)
        self._n_in, self._T, self._ticks = model.input_size, model.T_sim, model.T_sim + n
        self._sizes = model.layer_sizes
        self._tick_s = self.sys_tick_in_s or model.metadata.timing.tick_s
        self._input = snn.Population(size=model.input_size, neuron_model="spike_list", params={}, name="input")
        self._input.set_max_atoms_per_core(min(self.max_atoms_per_core, 100))
        self._pops, projections, pre = [], [], self._input
        for k, layer in enumerate(model.layers):
            last = k == n - 1
            size = layer.n_out
            params = {
                "threshold": (np.full(size, NON_SPIKING_THRESHOLD, np.float32) if last
                              else np.broadcast_to(layer.threshold, (size,)).astype(np.float32)),
                "alpha_decay": np.broadcast_to(layer.beta, (size,)).astype(np.float32),
                "i_offset": (np.zeros(size, np.float32) if layer.bias is None else layer.bias.astype(np.float32)),
                "v_init": 0.0, "v_reset": 0.0,
                "reset": "reset_to_v_reset" if layer.meta.reset == "zero" else "reset_by_subtraction",
            }
            pop = snn.Population(size=size, neuron_model="lif_no_delay", params=params,
                                 name="readout" if last else f"hidden{k}", record=["v"] if last else ["spikes"])
            pop.set_max_atoms_per_core(READOUT_ATOMS_PER_CORE if last else self.max_atoms_per_core)
            post_idx, pre_idx = np.nonzero(layer.weight)
            conns = [[int(i), int(j), int(layer.weight[j, i]), 0] for j, i in zip(post_idx, pre_idx)]
            projections.append(snn.Projection(pre=pre, post=pop, connections=conns, name=f"proj{k}"))
            self._pops.append(pop)
            pre = pop
        self._net = snn.Network("dsqn")
        self._net.add(self._input, *self._pops, *projections)
        self._fan_out = [layer.n_out for layer in model.layers]

    def _hardware(self):
        if self.simulator:
            if self._simulator_hw is None:
                from spinnaker2 import brian2_sim
                self._simulator_hw = brian2_sim.Brian2Backend()
            return self._simulator_hw
        from spinnaker2 import hardware
        return hardware.SpiNNaker2Chip(eth_ip=self.eth_ip)  # the team creates one per run

    def _spike_lists(self, spikes: InputLike) -> dict[int, list[int]]:
        if isinstance(spikes, np.ndarray):
            if spikes.shape != (self._T, self._n_in):
                raise SpikeInputError(f"raster has shape {spikes.shape}, expected ({self._T}, {self._n_in})")
            return {i: t for i, t in raster_to_spike_lists(spikes).items() if t}
        validate_spike_lists(spikes, self._n_in, self._T)
        return {int(i): [int(t) for t in ticks] for i, ticks in spikes.items() if len(ticks)}

    # ---------------------------------------------------------------- inference
    def infer(self, spikes: InputLike, *, record: Collection[str] = ()) -> InferResult:
        rec = check_record(record)
        if self._net is None:
            raise RuntimeError("call prepare(model) before infer")
        inputs = self._spike_lists(spikes)
        t0 = time.perf_counter_ns()
        self._input.params = inputs
        self._net.reset()
        hw = self._hardware()
        try:
            hw.run(self._net, self._ticks, sys_tick_in_s=self._tick_s, debug=False)
            hidden = [self._raster(pop.get_spikes(), pop.size) for pop in self._pops[:-1]]
            volts = self._pops[-1].get_voltages()
        except Exception as exc:  # py-spinnaker2 documents no exception types
            raise BackendError(f"spinnaker2 run failed: {type(exc).__name__}: {exc}") from exc
        finally:
            if not self.simulator:
                del hw
        latency = (time.perf_counter_ns() - t0) * 1e-9
        trace = np.stack([np.asarray(volts[j], dtype=np.float32)[: self._ticks]
                          for j in range(self._pops[-1].size)], axis=1)
        if trace.shape[0] != self._ticks:
            raise BackendError(f"spinnaker2 returned {trace.shape[0]} voltage samples, expected {self._ticks}")
        output = trace[-1].copy()
        in_raster = np.zeros((self._ticks, self._n_in), np.uint8)
        for i, ticks in inputs.items():
            in_raster[ticks, i] = 1
        layers = [in_raster] + hidden
        n_spk = [int(s.sum()) for s in layers]
        counts = OpCounts(synaptic_events=sum(c * f for c, f in zip(n_spk, self._fan_out)),
                          neuron_updates=sum(self._sizes[1:]) * self._ticks, spikes_per_layer=n_spk)
        energy = spinnaker2_model_energy(counts.synaptic_events, counts.neuron_updates,
                                         chip_time_s=self._ticks * self._tick_s,
                                         sim_time_s=self._T * self._tick_s) + [
            EnergyEstimate.unavailable("spinnaker2-board-power",
                                       "no board power measurement: py-spinnaker2's power API is UNCONFIRMED "
                                       "and not used")]
        return InferResult(output=output, action=decode_action(output), counts=counts, latency_s=latency,
                           energy=energy, spikes=layers if "spikes" in rec else None,
                           output_trace=trace if "output_trace" in rec else None)

    def _raster(self, spike_dict: dict, size: int) -> np.ndarray:
        raster = np.zeros((self._ticks, size), np.uint8)
        for j in range(size):
            ticks = [int(t) for t in spike_dict.get(j, [])]
            if any(not 0 <= t < self._ticks for t in ticks):
                raise BackendError(f"spinnaker2 returned a spike tick outside [0, {self._ticks})")
            raster[ticks, j] = 1
        return raster

    def close(self) -> None:
        self._net = None
        self._simulator_hw = None
