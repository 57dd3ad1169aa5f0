"""A test double of py-spinnaker2 (``spinnaker2``), modelling what its documentation states.

``install(monkeypatch)`` puts modules ``spinnaker2``, ``spinnaker2.snn``,
``spinnaker2.hardware`` and ``spinnaker2.brian2_sim`` into ``sys.modules``.
Modelled (from the project's py-spinnaker2 API notes):

* ``snn.Population(size, neuron_model, params, name=None, record=["spikes"])``
  with models ``spike_list`` (params ``{index: [ticks]}``) and ``lif_no_delay``
  (params threshold, alpha_decay, i_offset, v_init, v_reset: scalar or
  per-neuron; ``reset`` in {reset_by_subtraction, reset_to_v_reset});
  ``set_max_atoms_per_core``; ``params`` and ``record`` may be changed between
  runs (the team's examples reassign ``.params`` and append to ``.record``);
  ``record`` values ``spikes``, ``v`` and ``v_last`` (py-spinnaker2's snn API
  page: "v_last" records only the last timestep's voltage);
  ``get_spikes()`` -> {index: [ticks]} for every neuron; ``get_voltages()``
  -> {index: float array}: one value per tick with ``v``, the last tick's
  alone with ``v_last`` (the shape it comes back in is not documented: a
  1-element array here);
* ``snn.Projection(pre, post, connections)`` with ``[pre, post, weight, delay]``;
  lif_no_delay takes integer weights in [-127, 127] and delay 0;
* ``snn.Network(name)`` with ``add``, ``populations``, ``reset()``;
* ``hardware.SpiNNaker2Chip(eth_ip=...)`` and ``brian2_sim.Brian2Backend()``
  with ``run(net, timesteps, sys_tick_in_s=..., debug=...)``; a chip object
  serves one run (the team's documented practice), the simulator any number.
  ``runs()`` counts ``hw.run`` calls of both. A chip address listed in
  ``UNREACHABLE`` hangs in ``run`` (until ``release_hangs()``), as an
  unreachable board is reported to do (no documented exception types).

Dynamics of lif_no_delay per tick t: a spike sent at t - 1 (by a spike_list
or a lif population) arrives at t; ``v = alpha_decay * v + (sum(arriving
weights) + i_offset)`` in float32, in that order (the order py-spinnaker2 does
not document; this is the one spec/qsnn-format.md assumes); spike if
``v > threshold`` (strict); then
``v -= threshold`` or ``v = v_reset``; the recorded voltage is the post-reset
value. Stricter than the real package where it is undocumented: a re-run
without ``net.reset()`` is an error, and so are float or out-of-range weights.
Written independently of the emulator: per population, the synapse rows of
the neurons that fired (event driven), summed with ``np.bincount``.
"""

from __future__ import annotations

import sys
import threading
import types

import numpy as np

LIF_PARAMS = {"threshold", "alpha_decay", "i_offset", "v_init", "v_reset", "reset"}
RESETS = {"reset_by_subtraction", "reset_to_v_reset"}
RECORDS = {"spikes", "v", "v_last"}
UNREACHABLE: set[str] = set()
"""chip addresses whose runs hang (set by a test)"""
_hang_release = threading.Event()


class Population:
    def __init__(self, size, neuron_model, params, name=None, record=("spikes",)):
        if neuron_model not in ("spike_list", "lif_no_delay"):
            raise NotImplementedError(f"fake spinnaker2 models only spike_list and lif_no_delay, not {neuron_model}")
        self.size, self.neuron_model, self.params, self.name = int(size), neuron_model, params, name
        self.record = list(record)
        bad = set(self.record) - RECORDS
        if bad:
            raise ValueError(f"unknown record {bad}")
        if neuron_model == "lif_no_delay" and set(params) - LIF_PARAMS:
            raise KeyError(f"unknown lif_no_delay params {set(params) - LIF_PARAMS}")
        self.max_atoms_per_core = 250
        self._spikes = None
        self._voltages = None

    def set_max_atoms_per_core(self, n):
        if not 1 <= int(n) <= 256:
            raise ValueError("max atoms per core must be in [1, 256]")
        self.max_atoms_per_core = int(n)

    def _param(self, key, default):
        val = np.asarray(self.params.get(key, default), dtype=np.float32)
        if val.ndim == 0 or val.size == 1:
            return np.full(self.size, val.reshape(-1)[0], np.float32)
        assert len(val) == self.size, f"param {key} has {len(val)} values for {self.size} neurons"
        return val

    def get_spikes(self):
        if self._spikes is None or "spikes" not in self.record:
            raise RuntimeError(f"population {self.name}: spikes were not recorded")
        return {j: list(ts) for j, ts in enumerate(self._spikes)}

    def get_voltages(self):
        if self._voltages is None or not {"v", "v_last"} & set(self.record):
            raise RuntimeError(f"population {self.name}: neither 'v' nor 'v_last' was recorded")
        rows = self._voltages if "v" in self.record else self._voltages[-1:]
        return {j: rows[:, j].copy() for j in range(self.size)}


class Projection:
    def __init__(self, pre, post, connections, name=None):
        self.pre, self.post, self.name = pre, post, name
        if post.neuron_model == "spike_list":
            raise ValueError("a spike_list population takes no input")
        for c in connections:
            i, j, w, d = c
            if not isinstance(w, int) or not -127 <= w <= 127:
                raise ValueError(f"lif_no_delay weight {w!r} is not an integer in [-127, 127]")
            if d != 0:
                raise ValueError("lif_no_delay supports delay 0 only")
            if not (0 <= i < pre.size and 0 <= j < post.size):
                raise IndexError(f"connection {c} out of range")
        self.connections = [list(c) for c in connections]
        arr = np.asarray(self.connections, dtype=np.int64).reshape(-1, 4)
        arr = arr[np.argsort(arr[:, 0], kind="stable")]  # synapse rows by pre neuron
        self._post, self._w = arr[:, 1], arr[:, 2].astype(np.float64)
        self._row = np.searchsorted(arr[:, 0], np.arange(pre.size + 1))

    def drive(self, fired):
        """Summed weights arriving at each post neuron from the pre neurons ``fired`` (float64, exact)."""
        fired = np.asarray(fired, dtype=np.int64)
        start, lens = self._row[fired], self._row[fired + 1] - self._row[fired]
        idx = np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens - start, lens)
        return np.bincount(self._post[idx], weights=self._w[idx], minlength=self.post.size)


class Network:
    def __init__(self, name=None):
        self.name = name
        self.populations, self.projections = [], []
        self._stale = False

    def add(self, *objs):
        for o in objs:
            (self.populations if isinstance(o, Population) else self.projections).append(o)

    def validate(self):
        return True

    def reset(self):
        for p in self.populations:
            p._spikes = p._voltages = None
        self._stale = False


def simulate(net, timesteps):
    """Run the network for ``timesteps`` ticks, filling each population's recordings."""
    if net._stale:
        raise RuntimeError("network was run before; call net.reset() first")
    net._stale = True
    incoming = {id(p): [] for p in net.populations}
    for proj in net.projections:
        incoming[id(proj.post)].append(proj)
    state, params = {}, {}  # parameters are read once per run
    for p in net.populations:
        if p.neuron_model == "lif_no_delay":
            reset = p.params.get("reset", "reset_by_subtraction")
            if reset not in RESETS:
                raise ValueError(f"unknown reset {reset}")
            state[id(p)] = p._param("v_init", 0.0).copy()
            params[id(p)] = (p._param("alpha_decay", 0.0), p._param("i_offset", 0.0), p._param("threshold", 1.0),
                             p._param("v_reset", 0.0), reset)
        p._spikes = [[] for _ in range(p.size)]
        p._voltages = np.zeros((timesteps, p.size), np.float32)
    sent_last = {id(p): [] for p in net.populations}  # neuron indices that spiked at t - 1
    emits = {}  # spike_list population -> {tick: [indices]}
    for p in net.populations:
        if p.neuron_model == "spike_list":
            emits[id(p)] = {}
            for i, ts in p.params.items():
                for tick in ts:
                    emits[id(p)].setdefault(int(tick), []).append(int(i))
    for t in range(timesteps):
        sent_now = {}
        for p in net.populations:
            if p.neuron_model == "spike_list":
                sent_now[id(p)] = emits[id(p)].get(t, [])
                continue
            if set(p.record) - RECORDS:
                raise ValueError(f"unknown record {set(p.record) - RECORDS}")
            syn = np.zeros(p.size, np.float64)  # integer sums: exact in float64 and in float32
            for proj in incoming[id(p)]:
                syn += proj.drive(sent_last[id(proj.pre)])
            syn = syn.astype(np.float32)
            alpha, i_offset, thr, v_reset, reset = params[id(p)]
            v = alpha * state[id(p)] + (syn + i_offset)
            fired_now = np.flatnonzero(v > thr)
            if reset == "reset_by_subtraction":
                v[fired_now] -= thr[fired_now]
            else:
                v[fired_now] = v_reset[fired_now]
            state[id(p)] = v
            p._voltages[t] = v
            sent_now[id(p)] = fired_now.tolist()
        for p in net.populations:
            for j in sent_now[id(p)]:
                p._spikes[j].append(t)
        sent_last = sent_now


class Brian2Backend:
    runs = 0
    created = 0

    def __init__(self):
        Brian2Backend.created += 1

    def run(self, net, timesteps, sys_tick_in_s=1e-3, debug=False, **kw):
        Brian2Backend.runs += 1
        simulate(net, int(timesteps))


class SpiNNaker2Chip:
    created = 0
    runs = 0

    def __init__(self, eth_ip=None, **kw):
        SpiNNaker2Chip.created += 1
        self.eth_ip = eth_ip
        self._used = False

    def run(self, net, timesteps, sys_tick_in_s=1e-3, debug=False, **kw):
        if self._used:
            raise RuntimeError("the team's practice: a new SpiNNaker2Chip per run")
        self._used = True
        if self.eth_ip in UNREACHABLE:
            _hang_release.wait()
            raise TimeoutError(f"no answer from {self.eth_ip}")
        SpiNNaker2Chip.runs += 1
        simulate(net, int(timesteps))


def runs():
    """``hw.run`` calls that simulated a network, simulator and chip together."""
    return Brian2Backend.runs + SpiNNaker2Chip.runs


def release_hangs():
    """Let every hanging run of an unreachable chip end (with an error)."""
    _hang_release.set()


def install(monkeypatch):
    """Put the fake package into sys.modules (undone by monkeypatch)."""
    pkg = types.ModuleType("spinnaker2")
    pkg.__path__ = []
    snn = types.ModuleType("spinnaker2.snn")
    snn.Population, snn.Projection, snn.Network = Population, Projection, Network
    hardware = types.ModuleType("spinnaker2.hardware")
    hardware.SpiNNaker2Chip = SpiNNaker2Chip
    brian2_sim = types.ModuleType("spinnaker2.brian2_sim")
    brian2_sim.Brian2Backend = Brian2Backend
    pkg.snn, pkg.hardware, pkg.brian2_sim = snn, hardware, brian2_sim
    for name, mod in {"spinnaker2": pkg, "spinnaker2.snn": snn, "spinnaker2.hardware": hardware,
                      "spinnaker2.brian2_sim": brian2_sim}.items():
        if monkeypatch is None:
            sys.modules[name] = mod
        else:
            monkeypatch.setitem(sys.modules, name, mod)
    Brian2Backend.runs = Brian2Backend.created = SpiNNaker2Chip.created = SpiNNaker2Chip.runs = 0
    UNREACHABLE.clear()
    _hang_release.clear()
    return pkg
