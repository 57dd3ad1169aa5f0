"""SpiNNaker2 backend through py-spinnaker2 (the ``spinnaker2`` package; not on PyPI).

Install: ``pip install spinnaker2@git+https://gitlab.com/spinnaker2/py-spinnaker2.git``
(real hardware also needs the access-gated ``s2-sim2lab-app``). Without the
package the backend is listed as unavailable with that instruction, and
nothing here imports it until a network is built.

Mapping of a .qsnn model (spinnaker2 timing mode only), written against
py-spinnaker2's documented API (``snn.Population`` / ``Projection`` /
``Network``, ``hw.run``, ``get_spikes`` / ``get_voltages``, ``net.reset``):

* a run holds B copies of the network side by side (spatial batching): one
  population per layer holding every copy, copy c's neuron j at index
  ``c * n + j``, and block-diagonal projections, so copies never touch;
* input: one ``spike_list`` population, ``params = {index: [ticks]}``;
* every layer: one ``lif_no_delay`` population with per-neuron
  ``threshold`` (theta_q of that copy, so copies may differ), ``alpha_decay``
  (beta), ``i_offset`` (bias, 0 when absent), ``v_init`` 0, ``v_reset`` 0 and
  ``reset`` = ``reset_by_subtraction`` | ``reset_to_v_reset``;
* the readout is a ``lif_no_delay`` population with a threshold far above any
  reachable potential (``lif_no_delay`` has no 'no reset' option), recorded
  with ``"v_last"`` (the final potential only), or ``"v"`` when the caller
  asks for the output trace;
* projections: ``[pre, post, int weight, 0]`` for every nonzero weight;
* a run lasts T_sim + n_layers ticks (one tick per hop, input included), at
  ``sys_tick_in_s`` = the model's tick duration unless overridden.

Limits (from the public py-spinnaker2 examples and docs; the ones marked
"estimate" are not confirmed by the package's source):

* weights in [-127, 127]: ``lif_no_delay`` synapses hold an 8-bit signed
  weight as magnitude plus an excitatory/inhibitory bit (the ``lif`` synapse
  word is 4 bits + sign = +-15; py-spinnaker2's NIR converter scales
  ``*_no_delay`` weights to [-127, 127]), so -128 has no encoding;
* 148 processing elements (PEs) per chip for applications; neurons per PE:
  ``max_atoms_per_core`` (250, the lif default), at most 100 for the input
  ``spike_list`` (the team's examples), and fewer where a PE's synapse memory
  (estimate: 48 kB of 4-byte synapse words) cannot hold every incoming synapse;
* recording per PE fits a ~16k-word SRAM budget (estimate): spikes cost
  ``(n + 31) // 32 + 2`` words per tick, ``"v"`` ``1 + n`` words per tick (16
  readout neurons per PE then caps a traced run at 941 ticks), ``"v_last"``
  ``1 + n`` words in all;
* ticks shorter than 0.1 ms are refused: the chip has no barrier between
  PEs, and the team's examples use 1 to 10 ms.

UNCONFIRMED (no py-spinnaker2 source was available; see spec/qsnn-format.md
"Neuron dynamics"): the one-tick delay per projection, the update order within
a tick, that ``get_voltages()`` holds post-reset potentials, the shape of a
``"v_last"`` reading (read here as the last element of whatever comes back).

Chip sessions: py-spinnaker2's Brian2 simulator object is created once per
``prepare`` and reused; on hardware the package's documented practice is a new
``hardware.SpiNNaker2Chip`` per run (each run maps and loads the whole
experiment again), so one is created per run and dropped after it; a run that
does not finish within ``run_timeout_s`` is abandoned with a clear error.

Probes: ``latency_s`` is the measured host time (``perf_counter_ns`` around
network update, mapping, load, run and readback); :meth:`run_summary` gives
the number of runs, their host time and the chip time (ticks x tick) apart.
Energy: the two modelled SpiNNaker2 figures of
:func:`dsqn_sdk.energy.spinnaker2_model_energy` for the counted work over the
chip time of the runs, plus a measured figure that is unavailable (no board
power API is used).
"""

from __future__ import annotations

import ipaddress
import itertools
import math
import statistics
import sys
import threading
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field

import numpy as np

from dsqn_sdk.backend import (
    Backend,
    BackendError,
    BackendOptionError,
    BatchInferResult,
    Capabilities,
    InferResult,
    OpCounts,
    check_record,
    per_item_thresholds,
)
from dsqn_sdk.decoding import decode_action
from dsqn_sdk.encoding import SPIKE_GENERATORS
from dsqn_sdk.energy import EnergyEstimate, spinnaker2_model_energy
from dsqn_sdk.env_vars import env_value
from dsqn_sdk.format.model import QSNNModel
from dsqn_sdk.spikes import InputLike, SpikeInputError, check_raster_values, spike_lists_to_raster

INSTALL_HINT = ("py-spinnaker2 is not installed; it is not on PyPI: "
                "pip install spinnaker2@git+https://gitlab.com/spinnaker2/py-spinnaker2.git")
WEIGHT_RANGE = (-127, 127)
"""lif_no_delay synapse weights: 8-bit sign and magnitude (py-spinnaker2's s2_nir scales to [-127, 127])."""
MAX_ATOMS_PER_CORE = 250
"""Neurons per processing element for lif models (py-spinnaker2's default for its lif applications)."""
INPUT_ATOMS_PER_CORE = 100
"""Neurons per PE of the spike_list input (the value the py-spinnaker2 team's examples set)."""
READOUT_ATOMS_PER_CORE = 16
"""Readout neurons per PE while recording "v": (1 + n) words per tick of the PE's SRAM."""
USABLE_PES = 148
"""Processing elements available to applications on one SpiNNaker2 chip (152 minus system PEs)."""
MAX_RECORD_WORDS = 16_000
"""SRAM budget (32-bit words) for recordings per PE (~66 kB free of 128 kB). Estimate."""
SYNAPSE_BUDGET_BYTES = 48_000
"""SRAM per PE for the synapses of its neurons. Estimate (the rest of the free data region)."""
SYNAPSE_BYTES = 4
"""One lif_no_delay synapse word (8-bit weight, sign, target index). Estimate."""
MIN_TICK_S = 1e-4
"""Shortest tick accepted: the chip has no barrier, a PE that overruns its tick falls out of phase."""
NON_SPIKING_THRESHOLD = 1e9
"""Threshold that makes a lif_no_delay population non-spiking (used this way in the team's examples)."""
RUN_TIMEOUT_S = 120.0
"""Default limit for one hardware run (map, load, run, read back), after which it is abandoned."""
ENV_ETH_IP = "QSNN_SPINNAKER2_IP"
CONVERT_HINT = "qsnn convert CHECKPOINT.pt --target spinnaker2"


def _spike_words(atoms: int) -> int:
    return (atoms + 31) // 32 + 2


@dataclass(frozen=True)
class ChipLayout:
    """How one model's copies are spread over the PEs of one chip."""

    sizes: tuple[int, ...]
    """[n_inputs, n_1, ..., n_actions] of one copy"""
    atoms: tuple[int, ...]
    """neurons per PE of each population, input first"""

    def pes(self, copies: int) -> int:
        """PEs that ``copies`` copies need (each population split into PEs of ``atoms`` neurons)."""
        return sum(math.ceil(copies * n / a) for n, a in zip(self.sizes, self.atoms))

    def max_copies(self, usable: int = USABLE_PES) -> int:
        """Most copies that fit ``usable`` PEs (0 when not even one does)."""
        hi = max(1, usable * min(self.atoms) // min(self.sizes) + 1)
        lo = 0
        while lo < hi:  # largest c with pes(c) <= usable (pes grows with c)
            mid = (lo + hi + 1) // 2
            if self.pes(mid) <= usable:
                lo = mid
            else:
                hi = mid - 1
        return lo


def chip_layout(model: QSNNModel, max_atoms_per_core: int, trace: bool = False) -> ChipLayout:
    """Neurons per PE for every population of ``model`` (``trace``: the readout records "v")."""
    atoms = [min(max_atoms_per_core, INPUT_ATOMS_PER_CORE)]
    for k, layer in enumerate(model.layers):
        fits_synapses = max(1, SYNAPSE_BUDGET_BYTES // (SYNAPSE_BYTES * max(1, layer.n_in)))
        cap = READOUT_ATOMS_PER_CORE if trace and k == len(model.layers) - 1 else max_atoms_per_core
        atoms.append(min(cap, fits_synapses))
    return ChipLayout(sizes=tuple(model.layer_sizes), atoms=tuple(atoms))


@dataclass
class _ChipNetwork:
    """The py-spinnaker2 objects of ``copies`` copies of the prepared model."""

    copies: int
    trace: bool
    net: object
    input: object
    layers: list
    """one lif_no_delay population per layer, the readout last"""


@dataclass
class RunLog:
    """What the chip runs since ``prepare`` cost: host time measured, chip time = ticks x tick."""

    host_s: list[float] = field(default_factory=list)
    chip_s_per_run: float = 0.0
    copies_per_run: int = 0

    def summary(self) -> dict[str, float]:
        runs = len(self.host_s)
        return {"runs": runs, "copies_per_run": self.copies_per_run,
                "host_s_total": float(sum(self.host_s)),
                "host_s_median": float(statistics.median(self.host_s)) if runs else 0.0,
                "chip_s_per_run": self.chip_s_per_run, "chip_s_total": self.chip_s_per_run * runs}


class RunTimeout(BackendError):
    """A chip run that did not finish in time (the backend refuses further runs until prepared again)."""


def _call_py_spinnaker2(what: str, fn: Callable, *args, **kwargs):
    """Run a py-spinnaker2 call; any exception it raises becomes a BackendError naming ``what``."""
    try:
        return fn(*args, **kwargs)
    except Exception as exc:  # py-spinnaker2 documents no exception types
        raise BackendError(f"py-spinnaker2 {what} failed: {type(exc).__name__}: {exc}") from exc


def _with_timeout(fn: Callable[[], object], timeout_s: float | None, what: str):
    """``fn()`` in a daemon thread; a BackendError if it has not returned after ``timeout_s``."""
    if timeout_s is None:
        return fn()
    box: dict[str, object] = {}

    def target() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # handed to the caller's thread
            box["error"] = exc

    worker = threading.Thread(target=target, name="spinnaker2-run", daemon=True)
    worker.start()
    worker.join(timeout_s)
    if worker.is_alive():
        raise RunTimeout(f"{what} did not finish within {timeout_s:g} s (is the chip reachable and switched "
                           f"on? raise run_timeout_s for long runs)")
    if "error" in box:
        raise box["error"]  # type: ignore[misc]
    return box.get("value")


class SpiNNaker2Backend(Backend):
    """Runs a spinnaker2-mode .qsnn model on a SpiNNaker2 chip or py-spinnaker2's Brian2 simulator.

    Options (``qsnn run --backend-opt KEY=VALUE``): ``eth_ip`` (chip address, or $QSNN_SPINNAKER2_IP;
    without one the simulator runs), ``simulator`` (force the simulator), ``sys_tick_in_s`` (tick
    override), ``max_atoms_per_core`` (neurons per PE), ``max_copies`` (network copies per run; default
    as many as fit one chip), ``run_timeout_s`` (limit of one hardware run, which then runs in a worker
    thread; None runs it in the calling thread without a limit).
    """

    name = "spinnaker2"
    description = "SpiNNaker2 chip or its Brian2 simulator via py-spinnaker2 (spinnaker2 timing mode)"
    conformance_tolerance = "float_tol"

    def __init__(self, *, eth_ip: str | None = None, simulator: bool | None = None,
                 sys_tick_in_s: float | None = None, max_atoms_per_core: int = MAX_ATOMS_PER_CORE,
                 max_copies: int | None = None, run_timeout_s: float | None = RUN_TIMEOUT_S) -> None:
        """``eth_ip`` (or $QSNN_SPINNAKER2_IP) selects a chip; without one, or with ``simulator=True``,
        py-spinnaker2's ``brian2_sim.Brian2Backend`` runs the network."""
        self.eth_ip = eth_ip or env_value(ENV_ETH_IP) or None
        self.simulator = (self.eth_ip is None) if simulator is None else bool(simulator)
        if not self.simulator:
            if self.eth_ip is None:
                raise BackendOptionError("spinnaker2 backend: hardware needs eth_ip= or $QSNN_SPINNAKER2_IP")
            try:
                ipaddress.ip_address(self.eth_ip)
            except ValueError:
                raise BackendOptionError(f"spinnaker2 backend: eth_ip {self.eth_ip!r} is not an IP address") from None
        if max_copies is not None and int(max_copies) < 1:
            raise BackendOptionError(f"spinnaker2 backend: max_copies must be >= 1, got {max_copies}")
        if run_timeout_s is not None and not float(run_timeout_s) > 0:
            raise BackendOptionError(f"spinnaker2 backend: run_timeout_s must be > 0, got {run_timeout_s}")
        self.sys_tick_in_s = sys_tick_in_s
        self.max_atoms_per_core = int(max_atoms_per_core)
        self.max_copies = None if max_copies is None else int(max_copies)
        self.run_timeout_s = None if run_timeout_s is None else float(run_timeout_s)
        self._networks: dict[tuple[int, bool], _ChipNetwork] = {}
        self._simulator_hw = None
        self._broken: str | None = None
        self._log = RunLog()
        self.model: QSNNModel | None = None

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
            timing_modes=frozenset({"spinnaker2"}), generators=SPIKE_GENERATORS,
            batch=True, probes=frozenset({"latency", "energy-model"}),
            max_neurons_per_layer=USABLE_PES * self.max_atoms_per_core, weight_range=WEIGHT_RANGE,
            deterministic=True, device_energy=True)

    def platform_description(self) -> str:
        where = f"chip at {self.eth_ip}" if self.eth_ip else "py-spinnaker2 Brian2 simulator"
        module = sys.modules.get("spinnaker2")
        version = getattr(module, "__version__", None) or ("no version (not an installed package)"
                                                           if getattr(module, "__file__", None) is None else "?")
        return f"SpiNNaker2 ({where}); py-spinnaker2 {version}"

    # ---------------------------------------------------------------- checks
    def check(self, model: QSNNModel) -> list[str]:
        problems = super().check(model)
        if model.metadata.timing.mode != "spinnaker2":
            problems.append(f"a model in '{model.metadata.timing.mode}' timing runs on the chip only after "
                            f"conversion to spinnaker2 timing: {CONVERT_HINT} (or --timing spinnaker2), then "
                            "qsnn tune --backend spinnaker2")
        lo, hi = WEIGHT_RANGE
        if any(np.any((layer.weight < lo) | (layer.weight > hi)) for layer in model.layers):
            problems.append(f"the chip's synapses take [-127, 127]: reconvert with {CONVERT_HINT}, which clips "
                            "weights to that range")
        n = len(model.layers)
        for k, layer in enumerate(model.layers):
            if (k == n - 1) == layer.meta.spiking:
                problems.append(f"layer {k}: only the last layer is the non-spiking readout")
            if k < n - 1 and layer.meta.reset == "none":
                problems.append(f"layer {k}: reset 'none' on a spiking layer (lif_no_delay resets by "
                                "subtraction or to v_reset)")
        layout = chip_layout(model, self.max_atoms_per_core)
        if layout.pes(1) > USABLE_PES:
            problems.append(f"one copy needs {layout.pes(1)} processing elements (neurons per PE "
                            f"{', '.join(map(str, layout.atoms))}, input first); one chip has {USABLE_PES}")
        ticks = model.T_sim + n
        words = ticks * _spike_words(max(layout.atoms[1:-1], default=1))
        if n > 1 and words > MAX_RECORD_WORDS:
            problems.append(f"{ticks} ticks of spike recording need {words} words of a PE's SRAM "
                            f"(budget {MAX_RECORD_WORDS}): lower max_atoms_per_core or T_sim")
        tick = self.sys_tick_in_s or model.metadata.timing.tick_s
        if not tick >= MIN_TICK_S:
            problems.append(f"tick {tick:g} s is shorter than the {MIN_TICK_S:g} s this backend runs on the chip "
                            "(set a longer tick with --backend-opt sys_tick_in_s=...)")
        readout = model.layers[-1]
        bias = np.abs(readout.bias) if readout.bias is not None else 0.0
        bound = float(np.max(ticks * (np.abs(readout.weight.astype(np.float64)).sum(axis=1) + bias), initial=0.0))
        if bound >= NON_SPIKING_THRESHOLD:
            problems.append(f"readout potential could reach {bound:.3g}, above the non-spiking threshold "
                            f"{NON_SPIKING_THRESHOLD:g}")
        return problems

    def batch_limit(self, model: QSNNModel) -> int:
        """Network copies one chip run holds for ``model`` (its PEs, capped by ``max_copies``)."""
        fit = max(1, chip_layout(model, self.max_atoms_per_core).max_copies())
        return fit if self.max_copies is None else min(fit, self.max_copies)

    # ---------------------------------------------------------------- network
    def _prepare(self, model: QSNNModel) -> None:
        n = len(model.layers)
        self._n_in, self._T, self._ticks = model.input_size, model.T_sim, model.T_sim + n
        self._sizes = model.layer_sizes
        self._tick_s = float(self.sys_tick_in_s or model.metadata.timing.tick_s)
        self._layers = model.layers
        self._thresholds = [np.broadcast_to(np.asarray(layer.threshold, np.float32), (layer.n_out,)).copy()
                            for layer in model.layers[:-1]]
        self._networks = {}
        self._broken = None
        self._copies = self.batch_limit(model)
        self._log = RunLog(chip_s_per_run=self._ticks * self._tick_s, copies_per_run=self._copies)
        self._simulator_hw = None
        if self.simulator:
            self._simulator_hw = _call_py_spinnaker2("brian2_sim.Brian2Backend()", _new_simulator)
        self._network(1, False, 1)  # builds (and so checks) one copy now, not at the first inference

    def _network(self, copies: int, trace: bool, cap: int) -> _ChipNetwork:
        """A network of at least ``copies`` copies (at most ``cap``), built on first use; sizes are powers
        of two (or ``cap``), so few are built, and spare copies run idle."""
        size = min(cap, 1 << max(0, copies - 1).bit_length())
        key = (size, trace)
        if key not in self._networks:
            self._networks[key] = _call_py_spinnaker2("network construction", self._build, size, trace)
        return self._networks[key]

    def _build(self, copies: int, trace: bool) -> _ChipNetwork:
        from spinnaker2 import snn

        layout = chip_layout(self.model, self.max_atoms_per_core, trace)
        inp = snn.Population(size=copies * self._n_in, neuron_model="spike_list", params={}, name="input")
        inp.set_max_atoms_per_core(layout.atoms[0])
        pops, projections, pre = [], [], inp
        n = len(self._layers)
        for k, layer in enumerate(self._layers):
            last = k == n - 1
            size = copies * layer.n_out
            params = {
                "threshold": (np.full(size, NON_SPIKING_THRESHOLD, np.float32) if last
                              else np.tile(self._thresholds[k], copies)),
                "alpha_decay": np.tile(np.broadcast_to(layer.beta, (layer.n_out,)).astype(np.float32), copies),
                "i_offset": np.tile(np.zeros(layer.n_out, np.float32) if layer.bias is None
                                    else layer.bias.astype(np.float32), copies),
                "v_init": 0.0, "v_reset": 0.0,
                "reset": "reset_to_v_reset" if layer.meta.reset == "zero" else "reset_by_subtraction",
            }
            record = (["v"] if trace else ["v_last"]) if last else ["spikes"]
            pop = snn.Population(size=size, neuron_model="lif_no_delay", params=params,
                                 name="readout" if last else f"hidden{k}", record=record)
            pop.set_max_atoms_per_core(layout.atoms[k + 1])
            projections.append(snn.Projection(pre=pre, post=pop, connections=_block_diagonal(layer.weight, copies),
                                              name=f"proj{k}"))
            pops.append(pop)
            pre = pop
        net = snn.Network("dsqn")
        net.add(inp, *pops, *projections)
        return _ChipNetwork(copies=copies, trace=trace, net=net, input=inp, layers=pops)

    def _hardware(self):
        if self.simulator:
            return self._simulator_hw
        from spinnaker2 import hardware
        return hardware.SpiNNaker2Chip(eth_ip=self.eth_ip)  # the documented practice: one per run

    # ---------------------------------------------------------------- input
    def _rasters(self, rasters: np.ndarray, what: str = "batched rasters") -> np.ndarray:
        arr = rasters if isinstance(rasters, np.ndarray) else np.asarray(rasters)
        expected = (self._T, self._n_in)
        if arr.ndim != 3 or arr.shape[1:] != expected:
            raise SpikeInputError(f"{what} have shape {arr.shape}, expected (B, {expected[0]}, {expected[1]})")
        return check_raster_values(arr, analog=False, what=what) != 0

    def _raster(self, spikes: InputLike) -> np.ndarray:
        if isinstance(spikes, np.ndarray):
            if spikes.shape != (self._T, self._n_in):
                raise SpikeInputError(f"raster has shape {spikes.shape}, expected ({self._T}, {self._n_in})")
            return self._rasters(spikes[None], "raster")[0]
        return spike_lists_to_raster(spikes, self._n_in, self._T) != 0

    # ---------------------------------------------------------------- inference
    def infer(self, spikes: InputLike, *, record: Collection[str] = ()) -> InferResult:
        self._prepared_model()
        raster = self._raster(spikes)
        res = self._run_all(raster[None], [t[None] for t in self._thresholds], check_record(record))
        return InferResult(output=res.output[0], action=int(res.actions[0]), counts=res.counts[0],
                           latency_s=res.latency_s, energy=res.energy,
                           spikes=[s[0] for s in res.spikes] if res.spikes is not None else None,
                           output_trace=res.output_trace[0] if res.output_trace is not None else None)

    def infer_batch(self, rasters: np.ndarray, *, record: Collection[str] = ()) -> BatchInferResult:
        """B inferences in ⌈B / copies per run⌉ chip runs, equal to B ``infer`` calls."""
        self._prepared_model()
        arr = self._rasters(rasters)
        return self._run_all(arr, [np.broadcast_to(t, (len(arr), t.size)) for t in self._thresholds],
                             check_record(record))

    def infer_variants(self, rasters: np.ndarray, thresholds: Sequence[np.ndarray], *,
                       record: Collection[str] = ()) -> BatchInferResult:
        """B inferences, item b with its own hidden thresholds, in ⌈B / copies per run⌉ chip runs."""
        model = self._prepared_model()
        arr = self._rasters(rasters)
        spiking = [k for k, layer in enumerate(model.layers) if layer.meta.spiking]
        per_item = per_item_thresholds(thresholds, spiking, model, len(arr))
        return self._run_all(arr, per_item, check_record(record))

    def run_summary(self) -> dict[str, float]:
        """Runs since ``prepare``: count, copies per run, measured host time, chip time (ticks x tick)."""
        return self._log.summary()

    def _run_all(self, rasters: np.ndarray, thresholds: list[np.ndarray], rec: frozenset[str]) -> BatchInferResult:
        if self._broken:
            raise BackendError(self._broken)
        trace = "output_trace" in rec
        if trace and self._ticks * (1 + READOUT_ATOMS_PER_CORE) > MAX_RECORD_WORDS:
            raise BackendError(f"recording the readout voltage every tick caps a run at "
                               f"{MAX_RECORD_WORDS // (1 + READOUT_ATOMS_PER_CORE)} ticks; this model runs "
                               f"{self._ticks}: run without output traces (no --record)")
        copies = self._copies if not trace else min(
            self._copies, max(1, chip_layout(self.model, self.max_atoms_per_core, True).max_copies()))
        B = len(rasters)
        out = np.empty((B, self._sizes[-1]), np.float32)
        spikes = [np.zeros((B, self._ticks, n), np.uint8) for n in self._sizes[:-1]]
        traces = np.empty((B, self._ticks, self._sizes[-1]), np.float32) if trace else None
        host_s = 0.0
        for lo in range(0, B, copies):
            hi = min(B, lo + copies)
            host_s += self._run_chunk(rasters[lo:hi], [t[lo:hi] for t in thresholds], trace, copies, out[lo:hi],
                                      [s[lo:hi] for s in spikes], traces[lo:hi] if traces is not None else None)
        counts = [self._counts(b, spikes) for b in range(B)]
        # chip time: ticks x tick per inference, as if the copies ran one after another, so a batch's
        # figures equal its items run one by one (how the chip's power grows with copies is not modelled)
        energy = spinnaker2_model_energy(sum(c.synaptic_events for c in counts),
                                         sum(c.neuron_updates for c in counts),
                                         chip_time_s=B * self._ticks * self._tick_s,
                                         sim_time_s=B * self._T * self._tick_s, inferences=B) + [
            EnergyEstimate.unavailable("spinnaker2-board-power",
                                       "no board power measurement: py-spinnaker2's power API is UNCONFIRMED "
                                       "and not used")]
        return BatchInferResult(output=out, actions=np.asarray(decode_action(out), dtype=np.int64), counts=counts,
                                latency_s=host_s, energy=energy,
                                spikes=spikes if "spikes" in rec else None, output_trace=traces)

    def _run_chunk(self, rasters: np.ndarray, thresholds: list[np.ndarray], trace: bool, cap: int,
                   out: np.ndarray, spikes: list[np.ndarray], traces: np.ndarray | None) -> float:
        """One chip run for len(rasters) items; fills the output views; returns the host time."""
        used = len(rasters)
        chip = self._network(used, trace, cap)
        t0 = time.perf_counter_ns()
        chip.input.params = _spike_list_params(rasters, self._n_in)
        for k, pop in enumerate(chip.layers[:-1]):
            thr = np.tile(self._thresholds[k], chip.copies)
            thr[: used * thr.size // chip.copies] = thresholds[k].reshape(-1)
            pop.params["threshold"] = thr
        _call_py_spinnaker2("net.reset()", chip.net.reset)
        try:
            readback = _with_timeout(lambda: self._run_and_read(chip),
                                     None if self.simulator else self.run_timeout_s,
                                     f"the run on the SpiNNaker2 chip at {self.eth_ip}")
        except RunTimeout as exc:
            self._broken = f"an earlier run was abandoned ({exc}); prepare the model again"
            raise
        host = (time.perf_counter_ns() - t0) * 1e-9
        self._log.host_s.append(host)
        hidden, volts = readback
        for k, spk in enumerate(hidden):
            _fill_raster(spk, spikes[k + 1], self._sizes[k + 1], self._ticks)
        spikes[0][:, : self._T] = rasters
        self._read_readout(volts, used, out, traces)
        return host

    def _read_readout(self, volts: dict, used: int, out: np.ndarray, traces: np.ndarray | None) -> None:
        """Final potentials (and per-tick traces when recorded) of the ``used`` copies from ``get_voltages()``."""
        n_out = self._sizes[-1]
        for b in range(used):
            for j in range(n_out):
                v = np.asarray(volts.get(b * n_out + j, ()), dtype=np.float32).reshape(-1)
                if traces is not None:
                    if v.shape[0] != self._ticks:
                        raise BackendError(f"spinnaker2 returned {v.shape[0]} voltage samples, expected "
                                           f"{self._ticks}")
                    traces[b, :, j] = v
                elif v.size == 0:
                    raise BackendError(f"spinnaker2 returned no final voltage for readout neuron {b * n_out + j}")
                out[b, j] = v[-1]  # "v_last" holds only this one; its shape is not documented

    def _run_and_read(self, chip: _ChipNetwork):
        """hw.run and the readback; every py-spinnaker2 error becomes a BackendError."""
        try:
            hw = self._hardware()  # on hardware a new chip object, dropped when this call returns
            hw.run(chip.net, self._ticks, sys_tick_in_s=self._tick_s, debug=False)
            hidden = [pop.get_spikes() for pop in chip.layers[:-1]]
            volts = chip.layers[-1].get_voltages()
        except Exception as exc:  # py-spinnaker2 documents no exception types
            where = "simulator" if self.simulator else f"chip at {self.eth_ip}"
            raise BackendError(f"spinnaker2 run on the {where} failed: {type(exc).__name__}: {exc}") from exc
        return hidden, volts

    def _counts(self, b: int, spikes: list[np.ndarray]) -> OpCounts:
        n_spk = [int(s[b].sum()) for s in spikes]
        delivered = [int(s[b, :-1].sum()) for s in spikes]  # a spike of the final tick reaches no one
        return OpCounts(synaptic_events=sum(c * f for c, f in zip(delivered, self._sizes[1:])),
                        neuron_updates=sum(self._sizes[1:]) * self._ticks, spikes_per_layer=n_spk)

    def close(self) -> None:
        self._networks = {}
        self._simulator_hw = None
        self.model = None


def _new_simulator():
    from spinnaker2 import brian2_sim

    return brian2_sim.Brian2Backend()


def _block_diagonal(weight: np.ndarray, copies: int) -> list[list[int]]:
    """``[pre, post, w, 0]`` for every nonzero weight of every copy (copy c offset by c * size)."""
    n_out, n_in = weight.shape
    post, pre = np.nonzero(weight)
    w = weight[post, pre].astype(np.int64)
    offsets = np.arange(copies, dtype=np.int64)[:, None]
    pre_all = (offsets * n_in + pre).ravel().tolist()
    post_all = (offsets * n_out + post).ravel().tolist()
    w_all = np.tile(w, copies).tolist()
    return [[i, j, v, 0] for i, j, v in zip(pre_all, post_all, w_all)]


def _spike_list_params(rasters: np.ndarray, n_in: int) -> dict[int, list[int]]:
    """``{input index: [ticks]}`` of the copies' rasters (B, T, n_in), copy c at c * n_in + i."""
    b, t, i = np.nonzero(rasters)
    order = np.lexsort((t, i, b))
    params: dict[int, list[int]] = {}
    for idx, tick in zip((b[order] * n_in + i[order]).tolist(), t[order].tolist()):
        params.setdefault(idx, []).append(tick)
    return params


def _fill_raster(spike_dict: dict, raster: np.ndarray, size: int, ticks: int) -> None:
    """Write ``get_spikes()`` of a copies population into ``raster`` (used copies, ticks, size)."""
    lists = [list(v) for v in spike_dict.values()]
    index = np.repeat(np.fromiter(spike_dict.keys(), np.int64, len(lists)), [len(v) for v in lists])
    times = np.fromiter(itertools.chain.from_iterable(lists), np.int64, len(index))
    if times.size and (times.min() < 0 or times.max() >= ticks):
        raise BackendError(f"spinnaker2 returned a spike tick outside [0, {ticks})")
    copy, neuron = np.divmod(index, size)
    used = copy < raster.shape[0]  # the rest: idle copies filling the network's spare room
    raster[copy[used], times[used], neuron[used]] = 1
