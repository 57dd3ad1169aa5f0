"""Run a NIR graph in the SNN libraries that read NIR, and compare them with the emulator.

This is the harness of the interop matrix (``scripts/nir_interop_matrix.py`` and
``tests/test_nir_interop.py``): test support code, not part of the installed packages. Each library is
driven through its own public NIR API (snnTorch ``import_from_nir``/``export_to_nir``, spikingjelly
``nir_exchange``, norse ``from_nir``/``to_nir``, spyx ``from_nir``/``to_nir``, rockpool
``from_nir``/``to_nir``), on the same input spike rasters, and the readout's final membrane is taken from
that library's own state or record. A library that is not installed is reported as such
(:func:`library_status`), never faked.

How each library reads NIR's LIF (``tau dv/dt = (v_leak - v) + r I``, forward Euler
at ``dt``), and the correction that makes it agree with NIR (export_nir's ``reader``):

* snnTorch: ``beta = 1 - dt/tau`` with ``dt = 1e-4`` fixed; reset to zero, no delay;
  reads no LI/I node. Runs the portable graph as NIR says.
* spikingjelly: accepts ``r = tau/dt`` (input not decayed); fires on ``v >= threshold``
  where NIR says ``>``: thresholds one float32 step up.
* norse: ignores ``r`` (input gain ``dt/tau``); default ``dt = 1e-3``: ``r`` folded
  into the weights, and ``from_nir(graph, dt=<export dt>)``.
* spyx: ignores ``v_reset`` and ``r``; subtracts the threshold, tested on the previous step's
  membrane (the reset delay), one step late per layer; its ``to_nir`` writes ``r = beta``: import
  ``writer='spyx'`` (:mod:`dsqn_converters.nir_spyx`).
* rockpool: fails on LIF nodes; runs CubaLIF as the spinnaker2 timing's subtract-reset
  neuron with ``>=`` and up to 2**16 spikes per step: CubaLIF nodes with an instantaneous
  synapse, and ``max_spikes_per_dt = 1`` (:mod:`dsqn_converters.nir_rockpool`).
"""

from __future__ import annotations

import importlib.util
import io
import warnings
from contextlib import redirect_stdout
from dataclasses import dataclass
from typing import Callable

import numpy as np

from dsqn_converters.nir_common import SNNTORCH_DT

LIBRARIES = ("snntorch", "spikingjelly", "norse", "spyx", "rockpool")
"""libraries that run exported graphs (rockpool: the CubaLIF graph of --reader rockpool; its from_nir fails on
every LIF node)"""
IMPORT_LIBRARIES = ("snntorch", "spikingjelly", "norse", "rockpool", "spyx")
"""libraries whose own NIR export is imported and compared"""
_MODULE = {"snntorch": "snntorch", "spikingjelly": "spikingjelly", "norse": "norse", "rockpool": "rockpool",
           "spyx": "spyx"}


def library_status(library: str) -> str | None:
    """None when ``library`` can be used here, else the reason it cannot."""
    if library not in _MODULE:
        return f"unknown library {library!r}"
    if importlib.util.find_spec(_MODULE[library]) is None:
        return f"{library} is not installed (pip install -e '.[test]' installs it)"
    return None


@dataclass
class Agreement:
    """How a library's readouts compare with a reference on the same rasters."""

    library: str
    direction: str
    n: int
    action_agreement: float
    max_readout_error: float
    """max |readout - reference| / max |reference|"""

    def row(self) -> str:
        return (f"| {self.library} | {self.direction} | {self.n} | {self.action_agreement:.1%} | "
                f"{self.max_readout_error:.1e} |")


TIE_TOLERANCE = 1e-5
"""Q-values within this fraction of max |Q| count as a tie, decided by the lowest index (as the decoder does)"""


def compare(library: str, direction: str, ours: np.ndarray, reference: np.ndarray) -> Agreement:
    """Actions (argmax, ties within TIE_TOLERANCE x max|Q| to the lowest index on both sides) and readouts."""
    from dsqn_converters.fidelity import tie_aware_actions

    ours, reference = np.asarray(ours, np.float64), np.asarray(reference, np.float64)
    scale = float(np.max(np.abs(reference))) or 1.0
    tol = TIE_TOLERANCE * scale
    same = tie_aware_actions(ours, tol) == tie_aware_actions(reference, tol)
    return Agreement(library=library, direction=direction, n=int(reference.shape[0]),
                     action_agreement=float(np.mean(same)),
                     max_readout_error=float(np.max(np.abs(ours - reference)) / scale))


# ----------------------------------------------------------------------------- running a NIR graph
def _quiet(fn: Callable, *args, **kwargs):
    """Call a library function with its prints and warnings about NIR parameters silenced."""
    import logging

    level = logging.root.level
    logging.root.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            return fn(*args, **kwargs)
    finally:
        logging.root.setLevel(level)


def _readout_key(graph) -> str:
    """The node feeding the graph's Output (the readout)."""
    import nir

    out = next(k for k, v in graph.nodes.items() if isinstance(v, nir.Output))
    return next(a for a, b in graph.edges if b == out)


def _run_snntorch(graph, rasters: np.ndarray, dt: float) -> np.ndarray:
    import snntorch as snn
    import torch
    from snntorch.import_nir import import_from_nir

    if dt != SNNTORCH_DT:
        raise ValueError(f"snnTorch's import_from_nir assumes dt = {SNNTORCH_DT:g}")
    module = _quiet(import_from_nir, graph)
    readout = dict(module.named_modules())[_readout_key(graph)]
    for m in module.modules():
        if isinstance(m, snn.Leaky):
            m.init_hidden = True
            m.mem = torch.zeros(0)  # fresh state (Leaky re-initialises on a shape change)
    with torch.no_grad():
        for t in range(rasters.shape[1]):
            module(torch.as_tensor(rasters[:, t]))
    return readout.mem.double().numpy()


def _run_spikingjelly(graph, rasters: np.ndarray, dt: float) -> np.ndarray:
    import torch
    from spikingjelly.activation_based.nir_exchange import import_from_nir

    module = _quiet(import_from_nir, graph, dt=dt)
    key = _readout_key(graph)
    state = None
    with torch.no_grad():
        for t in range(rasters.shape[1]):
            _, state = module(torch.as_tensor(rasters[:, t]), state)
    return state[key][0].double().numpy()


def _run_norse(graph, rasters: np.ndarray, dt: float) -> np.ndarray:
    import norse.torch as norse
    import torch

    module = _quiet(norse.from_nir, graph, dt=dt)
    key = _readout_key(graph)
    state = None
    with torch.no_grad():
        for t in range(rasters.shape[1]):
            _, state = module(torch.as_tensor(rasters[:, t]), state)
    return state.state[key][0].v.double().numpy()


def _with_empty_ticks(rasters: np.ndarray, n: int) -> np.ndarray:
    """rasters (B, T, n_in) followed by ``n`` empty ticks (spyx's spikes leave each spiking layer one tick late)."""
    return np.concatenate([rasters, np.zeros((rasters.shape[0], n, rasters.shape[2]), np.float32)], axis=1)


def _spyx_readout(path: str, rasters: np.ndarray, dt: float) -> np.ndarray:
    """In a spawned process: run the NIR file ``path`` in spyx (jax) and return the final readout."""
    import jax.numpy as jnp
    import nir
    from spyx.nir import from_nir

    graph = nir.read(path)
    # spikes leave each spiking layer one tick late: one empty tick per spiking layer, then read the readout
    lag = sum(isinstance(v, nir.LIF) for v in graph.nodes.values()) - 1
    padded = _with_empty_ticks(rasters, lag)
    _, (_, states) = _quiet(from_nir, graph, jnp.asarray(padded.transpose(1, 0, 2)), dt=dt, return_all_states=True)
    return np.asarray(states[-1][-1], dtype=np.float64)


def _in_spawned_process(fn: Callable, *args):
    """``fn(*args)`` in a spawned process (jax starts threads; a later os.fork() of this process could deadlock)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def _run_spyx(graph, rasters: np.ndarray, dt: float) -> np.ndarray:
    """spyx runs in a spawned process (:func:`_in_spawned_process`)."""
    import tempfile
    from pathlib import Path

    import nir

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "graph.nir"
        nir.write(str(path), graph)
        return _in_spawned_process(_spyx_readout, str(path), rasters, dt)


def _chain_keys(graph) -> list[str]:
    """The graph's nodes from Input to Output (a chain), Input and Output excluded."""
    import nir

    nxt = dict(graph.edges)
    key = next(k for k, v in graph.nodes.items() if isinstance(v, nir.Input))
    keys = []
    while not isinstance(graph.nodes[nxt[key]], nir.Output):
        key = nxt[key]
        keys.append(key)
    return keys


def _run_rockpool(graph, rasters: np.ndarray, dt: float, max_spikes_per_dt: float | None = 1.0) -> np.ndarray:
    """rockpool's from_nir modules, run in the graph's order with rockpool's ``evolve(record=True)`` (the
    executor from_nir returns keeps the state of the first batch entry only). ``max_spikes_per_dt``: set on
    every LIFTorch (1: one spike per step, as the .qsnn neuron; None: rockpool's default, 2**16)."""
    import torch
    from rockpool.nn.modules import LIFTorch
    from rockpool.nn.modules.torch.nir import from_nir

    executor = _quiet(from_nir, graph)
    modules = [executor.get_submodule(key) for key in _chain_keys(graph)]
    x = torch.as_tensor(rasters)
    with torch.no_grad():
        for module in modules:
            if isinstance(module, LIFTorch) and max_spikes_per_dt is not None:
                module.max_spikes_per_dt = torch.tensor(float(max_spikes_per_dt))
            module.reset_state()
            x, _, record = module.evolve(x, record=True)
    return record["vmem"][:, -1].double().numpy()


_RUNNERS = {"snntorch": _run_snntorch, "spikingjelly": _run_spikingjelly, "norse": _run_norse, "spyx": _run_spyx,
            "rockpool": _run_rockpool}


def run_graph(library: str, graph, rasters: np.ndarray, *, dt: float = SNNTORCH_DT) -> np.ndarray:
    """Final readout membrane (B, n_out) of ``graph`` run by ``library`` on rasters (B, T, n_in)."""
    reason = library_status(library)
    if reason:
        raise RuntimeError(reason)
    return _RUNNERS[library](graph, np.ascontiguousarray(rasters, dtype=np.float32), dt)


# ----------------------------------------------------------------------------- DSQNs built in each library
@dataclass
class LibraryNet:
    """A DSQN-shaped network built in one library: its own NIR export and its own forward pass."""

    library: str
    graph: object
    """the nir.NIRGraph the library's exporter wrote"""
    run: Callable[[np.ndarray], np.ndarray]
    """rasters (B, T, n_in) -> final readout membrane (B, n_out), computed by the library itself"""


def dsqn_weights(sizes: tuple[int, ...], seed: int = 0) -> list[np.ndarray]:
    """Weights k * 2**-6 with max |k| = 127 per layer: int8 quantisation with lambda 1 is exact."""
    rng = np.random.default_rng(seed)
    out = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        q = rng.integers(-90, 128, size=(b, a)).astype(np.float32)
        q[0, 0] = 127.0
        out.append(q * np.float32(2.0 ** -6))
    return out


def build_snntorch(weights: list[np.ndarray], beta: float, threshold: float, beta_out: float) -> LibraryNet:
    """snn.Leaky chain, reset to zero, no reset delay; readout a Leaky that never fires."""
    import snntorch as snn
    import torch
    from snntorch.export_nir import export_to_nir

    mods: list[torch.nn.Module] = []
    for k, w in enumerate(weights):
        fc = torch.nn.Linear(w.shape[1], w.shape[0], bias=False)
        fc.weight.data = torch.as_tensor(w)
        last = k == len(weights) - 1
        n = w.shape[0]
        lif = snn.Leaky(beta=torch.full((n,), beta_out if last else beta),
                        threshold=torch.full((n,), 1e6 if last else threshold), init_hidden=True,
                        reset_mechanism="none" if last else "zero", reset_delay=False)
        mods += [fc, lif]
    net = torch.nn.Sequential(*mods)
    graph = _quiet(export_to_nir, net, torch.zeros(1, weights[0].shape[1]), ignore_dims=[0])

    def run(rasters: np.ndarray) -> np.ndarray:
        for m in net.modules():
            if isinstance(m, snn.Leaky):
                m.mem = torch.zeros(0)
        with torch.no_grad():
            for t in range(rasters.shape[1]):
                net(torch.as_tensor(rasters[:, t], dtype=torch.float32))
        return mods[-1].mem.double().numpy()

    return LibraryNet("snntorch", graph, run)


def build_spikingjelly(weights: list[np.ndarray], beta: float, threshold: float, beta_out: float) -> LibraryNet:
    """LIFNode chain (decay_input=False, v_reset=0); readout a LIFNode with an unreachable threshold."""
    import torch
    from spikingjelly.activation_based import functional, layer, neuron
    from spikingjelly.activation_based.nir_exchange import export_to_nir

    mods: list[torch.nn.Module] = []
    for k, w in enumerate(weights):
        fc = layer.Linear(w.shape[1], w.shape[0], bias=False)
        fc.weight.data = torch.as_tensor(w)
        last = k == len(weights) - 1
        b = beta_out if last else beta
        lif = neuron.LIFNode(tau=1.0 / (1.0 - b), decay_input=False, v_reset=0.0,
                             v_threshold=1e6 if last else threshold)
        mods += [fc, lif]
    net = torch.nn.Sequential(*mods)
    graph = _quiet(export_to_nir, net, torch.zeros(1, weights[0].shape[1]), dt=SNNTORCH_DT)

    def run(rasters: np.ndarray) -> np.ndarray:
        functional.reset_net(net)
        with torch.no_grad():
            for t in range(rasters.shape[1]):
                net(torch.as_tensor(rasters[:, t], dtype=torch.float32))
        return mods[-1].v.double().numpy()

    return LibraryNet("spikingjelly", graph, run)


def build_norse(weights: list[np.ndarray], beta: float, threshold: float, beta_out: float) -> LibraryNet:
    """LIFBoxCell chain (norse's current-free LIF, reset to zero) at dt = 1e-4; readout never fires."""
    import norse.torch as norse
    import torch

    dt = SNNTORCH_DT
    cells, fcs = [], []
    for k, w in enumerate(weights):
        fc = torch.nn.Linear(w.shape[1], w.shape[0], bias=False)
        fc.weight.data = torch.as_tensor(w / np.float32(1.0 - (beta_out if k == len(weights) - 1 else beta)))
        last = k == len(weights) - 1
        b = beta_out if last else beta
        n = w.shape[0]
        p = norse.LIFBoxParameters(tau_mem_inv=torch.full((n,), (1.0 - b) / dt),
                                   v_th=torch.full((n,), 1e6 if last else threshold),
                                   v_leak=torch.zeros(n), v_reset=torch.zeros(n))
        cells.append(norse.LIFBoxCell(p, dt=dt))
        fcs.append(fc)
    net = norse.SequentialState(*[m for pair in zip(fcs, cells) for m in pair])
    graph = _quiet(norse.to_nir, net, torch.zeros(1, weights[0].shape[1]))

    def run(rasters: np.ndarray) -> np.ndarray:
        state = None
        with torch.no_grad():
            for t in range(rasters.shape[1]):
                _, state = net(torch.as_tensor(rasters[:, t], dtype=torch.float32), state)
        return state[-1].v.double().numpy()

    return LibraryNet("norse", graph, run)


def build_rockpool(weights: list[np.ndarray], beta: float, threshold: float, beta_out: float) -> LibraryNet:
    """LinearTorch + LIFNeuronTorch chain at dt = 1e-3 (subtract reset, one spike per tick at most)."""
    import torch
    from rockpool.nn.combinators import Sequential
    from rockpool.nn.modules import LIFNeuronTorch, LinearTorch
    from rockpool.nn.modules.torch.nir import to_nir

    dt = ROCKPOOL_DT
    mods = []
    for k, w in enumerate(weights):
        last = k == len(weights) - 1
        n = w.shape[0]
        lin = LinearTorch((w.shape[1], n), has_bias=False)
        lin.weight.data = torch.as_tensor(np.ascontiguousarray(w.T))
        tau = -dt / np.log(beta_out if last else beta)
        mods += [lin, LIFNeuronTorch(n, tau_mem=torch.full((n,), tau), dt=dt, max_spikes_per_dt=torch.tensor(1.0),
                                     threshold=torch.full((n,), 1e6 if last else threshold))]
    net = Sequential(*mods)
    graph = _quiet(to_nir, net)
    readout = f"{len(mods) - 1}_LIFNeuronTorch"

    def run(rasters: np.ndarray) -> np.ndarray:
        net.reset_state()
        with torch.no_grad():
            _, _, record = net(torch.as_tensor(rasters, dtype=torch.float32), record=True)
        return record[readout]["vmem"][:, -1].double().numpy()

    return LibraryNet("rockpool", graph, run)


SPYX_DT = 1.0
"""the dt the spyx DSQN is exported with (spyx's to_nir default)"""


def _spyx_dsqn(weights: list[np.ndarray], beta: float, threshold: float, beta_out: float,
               rasters: np.ndarray | None):
    """In a spawned process: a spyx LIF chain; its to_nir graph (``rasters`` None) or its final readout on rasters
    (B, T, n_in) followed by one empty tick per spiking layer (spyx's spikes leave each layer one tick late)."""
    import jax.numpy as jnp
    import spyx.nn as snn
    from flax import nnx
    from spyx.nir import to_nir

    rngs = nnx.Rngs(0)
    mods = []
    for k, w in enumerate(weights):
        last = k == len(weights) - 1
        lin = nnx.Linear(w.shape[1], w.shape[0], use_bias=False, rngs=rngs)
        lin.kernel[...] = jnp.asarray(np.ascontiguousarray(w.T))
        mods += [lin, snn.LIF((w.shape[0],), beta=beta_out if last else beta, threshold=1e6 if last else threshold,
                              rngs=rngs)]
    net = snn.Sequential(*mods)
    if rasters is None:
        shapes = ({"input": np.array([weights[0].shape[1]])}, {"output": np.array([weights[-1].shape[0]])})
        return _quiet(to_nir, net, *shapes, dt=SPYX_DT)
    _, state = snn.run(net, jnp.asarray(_with_empty_ticks(rasters, len(weights) - 1)), batch_major=True)
    return np.asarray(state[-1], dtype=np.float64)


def build_spyx(weights: list[np.ndarray], beta: float, threshold: float, beta_out: float) -> LibraryNet:
    """nnx.Linear + spyx.nn.LIF chain (subtract reset from the previous step's membrane), exported at dt = 1;
    readout a LIF that never fires (to_nir leaves spyx.nn.LI out). Run in spawned processes."""
    graph = _in_spawned_process(_spyx_dsqn, weights, beta, threshold, beta_out, None)

    def run(rasters: np.ndarray) -> np.ndarray:
        return _in_spawned_process(_spyx_dsqn, weights, beta, threshold, beta_out,
                                   np.ascontiguousarray(rasters, dtype=np.float32))

    return LibraryNet("spyx", graph, run)


BUILDERS = {"snntorch": build_snntorch, "spikingjelly": build_spikingjelly, "norse": build_norse,
            "rockpool": build_rockpool, "spyx": build_spyx}


# ----------------------------------------------------------------------------- the matrix
def task_rasters(model, n_observations: int = 300, seed: int = 0) -> np.ndarray:
    """Input rasters (n, T_sim, n_in) of ``n_observations`` states of the model's task (random actions,
    seeded), encoded as the model's file says."""
    import gymnasium as gym

    from dsqn_sdk.encoding import Encoder

    encoder = Encoder.for_model(model)
    rng = np.random.default_rng(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        env = gym.make(model.metadata.task.env_id)
    rasters, episode = [], 0
    try:
        while len(rasters) < n_observations:
            obs, _ = env.reset(seed=seed + episode)
            done = False
            while not done and len(rasters) < n_observations:
                rasters.append(encoder.raster(obs, seed=seed, episode=episode, step=len(rasters)))
                obs, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
                done = terminated or truncated
            episode += 1
    finally:
        env.close()
    return np.stack(rasters).astype(np.float32)


def emulator_readout(model, rasters: np.ndarray) -> np.ndarray:
    """The emulator's final readout membrane in the float domain (integer domain / readout scale)."""
    from dsqn_sdk.registry import get_backend

    with get_backend("emulator") as backend:
        backend.prepare(model)
        out = np.asarray(backend.infer_batch(rasters).output, dtype=np.float64)
    return out / float(model.metadata.quantization.scale[-1])


def export_agreement(library: str, model, rasters: np.ndarray, *, corrected: bool = True,
                     portable: bool = True) -> Agreement:
    """Export ``model`` portably (with the library's correction unless ``corrected=False``), run it there.

    ``portable=False`` exports a model that is not portable (e.g. subtract reset) as is, with a LIF readout.
    """
    from dsqn_converters.nir_export import export_nir

    if portable:
        graph, _ = export_nir(model, reader=library if corrected else None, portable=True)
        direction = "export" if corrected else "export, uncorrected"
    else:
        graph, _ = export_nir(model, readout="lif")
        direction = "export, not portable"
    return compare(library, direction, run_graph(library, graph, rasters), emulator_readout(model, rasters))


@dataclass(frozen=True)
class ImportCorrection:
    """How to read one library's own NIR export so that it means what that library computes (import_nir's
    options; None leaves the option to the file, the writer's reading or the default)."""

    dt: float | None
    fires_on: str | None = None
    reset: str | None = None
    """the library's reset, where its file cannot say it (NIR's LIF resets to v_reset)"""
    reset_delay: bool | None = False
    timing_mode: str | None = None
    writer: str | None = None
    """import_nir's ``writer``: the library's own convention (rockpool: exact decay, subtract, >=, spinnaker2)"""


ROCKPOOL_DT = 1e-3
"""the dt the rockpool DSQN is built with (rockpool's default)"""
IMPORT_CORRECTIONS = {
    "snntorch": ImportCorrection(dt=SNNTORCH_DT),
    "spikingjelly": ImportCorrection(dt=SNNTORCH_DT, fires_on=">="),
    # norse's to_nir (dt=1e-3 by default) writes tau = 1e-3 / tau_mem_inv: 1e-3 times the time constant
    "norse": ImportCorrection(dt=SNNTORCH_DT * 1e-3),
    # rockpool's LIFNeuronTorch: exact decay (dt from its r), v >= threshold, subtract reset in the same step
    "rockpool": ImportCorrection(dt=None, reset_delay=None, writer="rockpool"),
    # spyx's LIF: decay r (to_nir writes r = beta), input unscaled, subtract reset with the reset delay
    "spyx": ImportCorrection(dt=None, reset_delay=None, writer="spyx"),
}


def import_agreement(library: str, rasters: np.ndarray, *, sizes=(8, 64, 64, 2), beta: float = 0.8,
                     threshold: float = 0.5, beta_out: float = 0.875, seed: int = 0, path=None,
                     correction: ImportCorrection | None = None) -> Agreement:
    """Build a DSQN in ``library``, export it with the library's exporter, import it here, compare outputs.

    With ``path`` the graph goes through a file (nir.write, then the safe reader), as a user's would.
    ``correction`` replaces the library's :data:`IMPORT_CORRECTIONS` entry (to show what it corrects).
    """
    from dsqn_converters.nir_import import import_nir
    from dsqn_converters.nir_reading import read_nir_file

    net = BUILDERS[library](dsqn_weights(sizes, seed), beta, threshold, beta_out)
    graph = net.graph
    if path is not None:
        import nir

        nir.write(str(path), graph)
        graph = read_nir_file(path)
    fix = correction or IMPORT_CORRECTIONS[library]
    model, _ = import_nir(graph, T_sim=rasters.shape[1], env_id="CartPole-v0" if sizes[0] == 8 else "Acrobot-v1",
                          dt=fix.dt, fires_on=fix.fires_on, reset=fix.reset, reset_delay=fix.reset_delay,
                          timing_mode=fix.timing_mode, writer=fix.writer)
    return compare(library, "import", emulator_readout(model, rasters), net.run(rasters))


def export_model(library: str, task: str):
    """The model of ``task`` the export direction uses for ``library``: zero reset, except for spyx (which
    reads every LIF as subtract reset with the reset delay: the shipped model) and rockpool (which runs the
    spinnaker2 timing's subtract-reset neuron: the shipped spinnaker2 model)."""
    shipped = {"spyx": task, "rockpool": f"{task}-s2"}
    if library in shipped:
        from importlib.resources import files

        from dsqn_sdk.format import read_qsnn

        return read_qsnn(files("dsqn_sdk.models") / f"{shipped[library]}.qsnn")
    return zero_reset_shipped_model(task)


def rockpool_default_spikes_agreement(model, rasters: np.ndarray) -> Agreement:
    """The --reader rockpool export run with rockpool's default max_spikes_per_dt (floor(v/threshold) spikes
    per step, each subtracting the threshold) instead of 1."""
    from dsqn_converters.nir_export import export_nir

    graph, _ = export_nir(model, reader="rockpool")
    ours = _run_rockpool(graph, np.ascontiguousarray(rasters, dtype=np.float32), SNNTORCH_DT, max_spikes_per_dt=None)
    return compare("rockpool", "export, default max_spikes_per_dt", ours, emulator_readout(model, rasters))


def zero_reset_shipped_model(task: str):
    """The shipped ``task`` checkpoint (cartpole, acrobot) converted with reset zero and no reset delay."""
    from importlib.resources import files

    from dsqn_converters.convert import convert_checkpoint
    from dsqn_converters.snntorch_checkpoint import Architecture

    source = files("dsqn_sdk.models") / f"{task}.pt"
    model, _, _ = convert_checkpoint(str(source), arch=Architecture(reset="zero", reset_delay=False))
    return model


MATRIX_HEADER = ("| library | direction | observations | action agreement | max readout error / scale |\n"
                 "|---|---|---|---|---|")
