"""The emulator against the SNN implementations a user would pick instead, same network, same spikes.

    python bench/bench_peers.py [--quick] [--json out.json]

Peers, all on one thread in this one process (``XLA_FLAGS`` one-thread Eigen, ``torch.set_num_threads(1)``),
and the process pinned to one CPU (``--cpu``; ``--cpu any`` leaves the affinity alone), so that no
library's helper threads work on a second core and every implementation runs on the same core:

* **JAX LIF** (``jax.lax.scan`` over ticks, the whole inference one ``jax.jit`` function; compile time
  excluded by a warm-up call per input shape). Needs ``pip install "dsqn-sdk[bench]"``; skipped if jax
  is missing.
* **spyx** (if installed: ``pip install spyx``): flax.nnx ``Linear`` + ``spyx.nn.LIF`` / ``LI`` layers
  run by ``spyx.nn.run`` (a ``jax.lax.scan``) under ``jax.jit``; one empty input tick per hidden layer
  is appended because spyx passes spikes on one tick later.
* **snnTorch**: ``nn.Linear`` + ``snn.Leaky`` per layer, tick by tick, ``torch.no_grad``.
* **torch layer-wise**: each layer's input currents for every tick in one matmul, then the membrane
  recurrence over ticks (valid for feed-forward snntorch-mode models), ``torch.inference_mode``.

Every peer's outputs are checked against the emulator's on the same rasters before anything is timed.
Calls of the implementations are interleaved (round by round), so machine load hits all alike; figures
are medians. Figures:

1. batch 1: median of single ``infer`` calls (the emulator's whole call: input checks and result
   objects included; a peer's call includes moving the input in and the output back to NumPy);
2. batch 10,000: inferences per second of one batched call; for the emulator also on silent rasters
   (no input spike at all), as a share of the time of the real batch: what the neuron updates cost
   whatever the spikes;
3. closed loop, CartPole-v0, the full runner (``run_model``, probes on): env steps per second with
   one env and with 256 envs; the JAX peer runs in the same runner as a backend. Each control step is
   split into inference and the rest, and the 256 environments' step is also timed alone (gymnasium's
   vectorised CartPole), which bounds the ratio any inference speed can give;
4. width scaling [8, W, W, 2], W = 1024, random int8 weights, thresholds set for about 20 % hidden spike
   density: batched inferences per second.

Each figure prints the ratio emulator / peer and the target it is measured against.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Collection

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_emulator import (  # noqa: E402
    SHAPES,
    load_model,
    machine,
    random_model_at_rate,
    rollout_observations,
    snntorch_batched_network,
)

from dsqn_sdk.backend import Backend, BatchInferResult, Capabilities, InferResult, OpCounts  # noqa: E402
from dsqn_sdk.decoding import decode_action  # noqa: E402
from dsqn_sdk.spikes import as_raster  # noqa: E402

TARGETS = {
    ("cartpole", "batch1_us"): 5.0,
    ("cartpole", "batch1_vs_jax"): 6.0,
    ("acrobot", "batch1_vs_jax"): 5.0,
    ("cartpole", "batch_per_s"): 1_000_000.0,
    ("cartpole", "batch_vs_jax"): 2.0,
    ("acrobot", "batch_vs_jax"): 2.0,
    ("loop", "1_env_per_s"): 30_000.0,
    ("loop", "256_env_per_s"): 250_000.0,
    ("loop", "256_env_vs_jax"): 3.0,
    ("width", "batch_vs_jax"): 2.0,
}


# ----------------------------------------------------------------------------- peers
def model_arrays(model) -> list[dict]:
    """Per layer: float32 weights (n_out, n_in), per-neuron threshold / beta / bias, reset kind."""
    out = []
    for layer in model.layers:
        n = layer.n_out
        out.append(dict(
            w=np.asarray(layer.weight, np.float32), thr=np.broadcast_to(np.float32(layer.threshold), (n,)).copy(),
            beta=np.broadcast_to(np.float32(layer.beta), (n,)).copy(),
            bias=np.zeros(n, np.float32) if layer.bias is None else np.asarray(layer.bias, np.float32).reshape(n),
            reset=layer.meta.reset))
    return out


def require_peer_timing(model) -> None:
    """The peers implement snnTorch's Leaky timing (all layers in the same tick) with delayed reset."""
    t = model.metadata.timing
    if t.mode != "snntorch" or not t.reset_delay:
        raise SystemExit(f"the peers implement snntorch timing with reset_delay; this model has mode {t.mode!r}, "
                         f"reset_delay={t.reset_delay}")


def jax_lif_network(model) -> Callable:
    """jit-compiled fn(rasters (T, B, n_in) float32) -> (readout (B, n_actions), spikes per layer (B, layers)).

    snnTorch Leaky arithmetic with delayed reset: the reset flag comes from the stored membrane.
    """
    import jax
    import jax.numpy as jnp

    require_peer_timing(model)
    layers = model_arrays(model)
    wt = [jnp.asarray(p["w"].T) for p in layers]
    thr = [jnp.asarray(p["thr"]) for p in layers]
    beta = [jnp.asarray(p["beta"]) for p in layers]
    bias = [jnp.asarray(p["bias"]) for p in layers]
    resets = [p["reset"] for p in layers]
    last = len(layers) - 1

    def tick(v, x):
        new, counts = [], [x.sum(axis=1)]
        for k in range(len(layers)):
            cur = x @ wt[k] + bias[k]
            if k == last:
                new.append(beta[k] * v[k] + cur)
                break
            r = (v[k] > thr[k]).astype(jnp.float32)
            if resets[k] == "subtract":
                u = beta[k] * v[k] + cur - r * thr[k]
            elif resets[k] == "zero":
                u = beta[k] * ((1.0 - r) * v[k]) + cur
            else:
                u = beta[k] * v[k] + cur
            x = (u > thr[k]).astype(jnp.float32)
            new.append(u)
            counts.append(x.sum(axis=1))
        return tuple(new), jnp.stack(counts, axis=1)

    @jax.jit
    def run(rasters):
        b = rasters.shape[1]
        v0 = tuple(jnp.zeros((b, p["w"].shape[0]), jnp.float32) for p in layers)
        v, counts = jax.lax.scan(tick, v0, rasters)
        return v[-1], counts.sum(axis=0)

    return run


def spyx_network(model) -> Callable | None:
    """spyx (flax.nnx ``Linear`` + ``spyx.nn.LIF`` layers, ``LI`` readout, ``spyx.nn.run``) under one
    ``jax.jit``: fn(rasters (T, B, n_in)) -> readout (B, n_actions); None when the model is outside what
    spyx's neurons express here (per-layer scalar beta and threshold, subtract reset, no bias).

    spyx's LIF emits the spike of the stored membrane, the same reset rule as snnTorch's delayed reset,
    so each hidden layer passes its spikes on one tick later: the input gets one empty tick per hidden
    layer appended, and the readout after them equals the emulator's.
    """
    import flax.nnx as nnx
    import jax
    import jax.numpy as jnp
    import spyx

    require_peer_timing(model)
    last = len(model.layers) - 1
    if any(layer.bias is not None or np.size(layer.beta) != 1 or np.size(layer.threshold) != 1
           or (k < last and layer.meta.reset != "subtract") for k, layer in enumerate(model.layers)):
        return None
    rngs = nnx.Rngs(0)
    layers = []
    for k, layer in enumerate(model.layers):
        linear = nnx.Linear(layer.n_in, layer.n_out, use_bias=False, rngs=rngs)
        linear.kernel.value = jnp.asarray(np.asarray(layer.weight, np.float32).T)
        layers.append(linear)
        if k == last:
            layers.append(spyx.nn.LI((layer.n_out,), beta=float(layer.beta), rngs=rngs))
        else:
            layers.append(spyx.nn.LIF((layer.n_out,), beta=float(layer.beta), threshold=float(layer.threshold),
                                      rngs=rngs))
    graph, params = nnx.split(spyx.nn.Sequential(*layers))

    @jax.jit
    def run(rasters):
        outputs, _ = spyx.nn.run(nnx.merge(graph, params), jnp.pad(rasters, ((0, last), (0, 0), (0, 0))))
        return outputs[-1]

    return run


def torch_layerwise_network(model) -> Callable:
    """fn(rasters (T, B, n_in) tensor) -> readout (B, n_actions): one matmul per layer over all ticks."""
    import torch

    require_peer_timing(model)
    layers = [{k: torch.tensor(v) if isinstance(v, np.ndarray) else v for k, v in p.items()}
              for p in model_arrays(model)]
    last = len(layers) - 1

    def forward(rasters):
        x = rasters
        for k, p in enumerate(layers):
            cur = x @ p["w"].T + p["bias"]            # (T, B, n_out), every tick at once
            v = torch.zeros(cur.shape[1:])
            if k == last:
                for t in range(cur.shape[0]):
                    v = p["beta"] * v + cur[t]
                return v
            spikes = torch.empty_like(cur)
            for t in range(cur.shape[0]):
                r = (v > p["thr"]).float()
                if p["reset"] == "subtract":
                    v = p["beta"] * v + cur[t] - r * p["thr"]
                elif p["reset"] == "zero":
                    v = p["beta"] * ((1 - r) * v) + cur[t]
                else:
                    v = p["beta"] * v + cur[t]
                spikes[t] = (v > p["thr"]).float()
            x = spikes
        return x

    return forward


class ArrayCounts(list):
    """Per-item OpCounts of a batch built on access, with the (B, layers) spike array the runner reads."""

    def __init__(self, spikes: np.ndarray):
        super().__init__()
        self.spikes_per_layer = spikes

    def __len__(self) -> int:
        return len(self.spikes_per_layer)

    def __getitem__(self, i):
        return OpCounts(0, 0, self.spikes_per_layer[i].tolist())

    def __iter__(self):
        return (self[i] for i in range(len(self)))


class JaxLIFBackend(Backend):
    """The JAX LIF peer as a backend, so it runs in the same closed-loop runner as the emulator.

    Batches are padded to the next power of two (one compiled shape each, warmed up by a first run);
    preparing the same model again keeps the compiled function. It reports no energy and no operation
    counts (zeros), only spikes per layer.
    """

    name = "jax-lif-peer"
    _key = None

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities(timing_modes=frozenset({"snntorch"}),
                            generators=frozenset({"poisson", "regular", "current"}), batch=True)

    def _prepare(self, model) -> None:
        import jax.numpy as jnp

        key = model.metadata.root.content_sha256 or id(model)
        if key != self._key:
            self._jnp = jnp
            self._run = jax_lif_network(model)
            self._key = key

    def infer(self, spikes, *, record: Collection[str] = ()) -> InferResult:
        raster = as_raster(spikes, self.model.input_size, self.model.T_sim)
        t0 = time.perf_counter_ns()
        out, counts = self._run(self._jnp.asarray(raster[:, None]))
        out = np.asarray(out)[0]
        latency = (time.perf_counter_ns() - t0) * 1e-9
        return InferResult(output=out, action=decode_action(out), counts=OpCounts(0, 0, np.asarray(counts)[0].tolist()),
                           latency_s=latency)

    def infer_batch(self, rasters: np.ndarray, *, record: Collection[str] = ()) -> BatchInferResult:
        b = len(rasters)
        padded = 1 << max(0, (b - 1).bit_length())
        x = np.zeros((rasters.shape[1], padded, rasters.shape[2]), np.float32)
        x[:, :b] = np.swapaxes(rasters, 0, 1)
        t0 = time.perf_counter_ns()
        out, counts = self._run(self._jnp.asarray(x))
        out = np.asarray(out)[:b]
        latency = (time.perf_counter_ns() - t0) * 1e-9
        return BatchInferResult(output=out, actions=decode_action(out), counts=ArrayCounts(np.asarray(counts)[:b]),
                                latency_s=latency)


# ----------------------------------------------------------------------------- timing
def interleaved_calls(fns: dict[str, Callable], args: list, calls: dict[str, int], rounds: int = 10) -> dict[str, float]:
    """Median seconds per call of each fn (``calls[name]`` timed calls each), the fns taking turns in
    ``rounds`` rounds, after a warm-up."""
    samples: dict[str, list[int]] = {name: [] for name in fns}
    clock = time.perf_counter_ns
    for name, fn in fns.items():
        for a in args[:20]:
            fn(a)
    for r in range(rounds):
        for name, fn in fns.items():
            out = samples[name]
            per_round = max(1, calls[name] // rounds)
            for i in range(per_round):
                a = args[(r * per_round + i) % len(args)]
                t0 = clock()
                fn(a)
                out.append(clock() - t0)
    return {name: float(np.median(s)) * 1e-9 for name, s in samples.items()}


def interleaved_once(fns: dict[str, Callable], repeats: int, cores: dict[str, float] | None = None) -> dict[str, float]:
    """Median seconds of one call of each fn, the fns taking turns ``repeats`` times (after one warm-up).
    ``cores``, if given, receives each fn's median process CPU time per wall time (about 1.0 on one core;
    more if its threads also ran on other cores)."""
    for fn in fns.values():
        fn()
    samples: dict[str, list[float]] = {name: [] for name in fns}
    busy: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            wall = time.perf_counter() - t0
            samples[name].append(wall)
            busy[name].append((time.process_time() - c0) / wall)
    if cores is not None:
        cores.update({name: float(np.median(b)) for name, b in busy.items()})
    return {name: float(np.median(s)) for name, s in samples.items()}


# ----------------------------------------------------------------------------- checks
def check_agreement(model, rasters: np.ndarray, peers: dict[str, Callable[[np.ndarray], np.ndarray]]) -> dict:
    """Largest |peer - emulator| readout difference on ``rasters`` (B, T, n) and the action agreement;
    raises if a peer disagrees beyond float32 rounding of the readout."""
    from dsqn_backends.emulator import EmulatorBackend

    emu = EmulatorBackend()
    emu.prepare(model)
    ref = emu.infer_batch(rasters).output
    scale = max(1.0, float(np.abs(ref).max()))
    report = {}
    for name, fn in peers.items():
        got = np.asarray(fn(rasters), dtype=np.float32)
        diff = float(np.abs(got - ref).max())
        if diff > 1e-4 * scale:
            raise AssertionError(f"{name} disagrees with the emulator: max |difference| {diff:g} (scale {scale:g})")
        report[name] = dict(max_abs_diff=diff, actions_equal=float(np.mean(decode_action(got) == decode_action(ref))))
    return report


# ----------------------------------------------------------------------------- figures
def rasters_for(model, n: int, seed: int = 1) -> np.ndarray:
    from dsqn_sdk.encoding import Encoder

    obs = rollout_observations(model.metadata.task.env_id, n, seed=seed)
    enc = Encoder.for_model(model)
    return np.stack([enc.raster(o, seed, 0, i) for i, o in enumerate(obs)])


def peer_fns(model, have_jax: bool):
    """Batched peer callables on NumPy rasters (B, T, n) -> readout (B, n_actions) as NumPy."""
    import torch

    snn_fwd = snntorch_batched_network(model)
    lw_fwd = torch_layerwise_network(model)

    def snntorch_fn(r):
        with torch.no_grad():
            return snn_fwd(torch.from_numpy(np.ascontiguousarray(np.swapaxes(r, 0, 1)))).numpy()

    def layerwise_fn(r):
        with torch.inference_mode():
            return lw_fwd(torch.from_numpy(np.ascontiguousarray(np.swapaxes(r, 0, 1)))).numpy()

    fns = {"snnTorch": snntorch_fn, "torch layer-wise": layerwise_fn}
    if have_jax:
        import jax.numpy as jnp

        jax_run = jax_lif_network(model)

        def jax_fn(r):
            return np.asarray(jax_run(jnp.asarray(np.swapaxes(r, 0, 1)))[0])
        fns = {"JAX LIF": jax_fn, **fns}
        spyx_run = spyx_network(model) if have_spyx() else None
        if spyx_run is not None:
            fns = {"JAX LIF": jax_fn, "spyx": lambda r: np.asarray(spyx_run(jnp.asarray(np.swapaxes(r, 0, 1)))),
                   **{k: v for k, v in fns.items() if k != "JAX LIF"}}
    return fns


def have_spyx() -> bool:
    try:
        import spyx  # noqa: F401
    except ImportError:
        return False
    return True


def bench_shape(name: str, args, have_jax: bool) -> dict:
    from dsqn_backends.emulator import EmulatorBackend

    model, origin = load_model(name, SHAPES[name], None)
    rasters = rasters_for(model, 1000)
    res: dict = {"model": origin, "shape": list(model.layer_sizes), "T_sim": model.T_sim}
    peers = peer_fns(model, have_jax)
    res["agreement"] = check_agreement(model, rasters[:200], peers)
    emu = EmulatorBackend()
    emu.prepare(model)
    single = list(rasters)
    one = {"emulator": emu.infer, **{p: (lambda r, f=f: f(r[None])) for p, f in peers.items()}}
    calls = {p: args.calls if p in ("emulator", "JAX LIF", "spyx") else args.torch_calls for p in one}
    res["batch1_s"] = interleaved_calls(one, single, calls)
    big = np.ascontiguousarray(np.resize(rasters, (args.batch,) + rasters.shape[1:]))
    many = {"emulator": lambda: emu.infer_batch(big), **{p: (lambda f=f: f(big)) for p, f in peers.items()}}
    res["batch_cores"] = {}
    res["batch_s"] = interleaved_once(many, args.repeats, res["batch_cores"])
    res["batch"] = args.batch
    silent = np.zeros_like(big)   # no input spike at all: what the neuron updates cost by themselves
    res["silent_batch_s"] = interleaved_once({"emulator": lambda: emu.infer_batch(big),
                                              "silent": lambda: emu.infer_batch(silent)}, args.repeats)
    return res


def bench_loop(args, have_jax: bool) -> dict:
    from dsqn_sdk.runner import run_model

    backends: dict[str, object] = {"emulator": "emulator"}   # by name: a fresh emulator per run
    if have_jax:
        backends["JAX LIF"] = JaxLIFBackend()   # one instance: its compiled shapes are kept between runs
    res = {}
    for k, episodes in ((1, args.loop_episodes_1), (256, args.loop_episodes_256)):
        rates: dict[str, list[float]] = {name: [] for name in backends}
        inference_s: dict[str, list[float]] = {name: [] for name in backends}
        for backend in backends.values():   # warm-up: compiles, and every batch shape a run meets
            run_model("cartpole", backend, episodes=episodes, num_envs=k)
        for _ in range(args.repeats):
            for name, backend in backends.items():
                rep = run_model("cartpole", backend, episodes=episodes, num_envs=k)
                rates[name].append(rep.summary.env_steps_per_s)
                # the runner's latencies are per env (a batch's time / live envs): x k = one control step's
                inference_s[name].append(rep.summary.latency_s.mean * k)
        res[f"{k}_env"] = {name: float(np.median(r)) for name, r in rates.items()}
        res[f"{k}_env_step_split"] = {
            name: {"step_s": float(np.median([k / r for r in rates[name]])),
                   "inference_s": float(np.median(inference_s[name]))} for name in backends}
        res[f"{k}_env_episodes"] = episodes
    res["256_env_vector_step_s"] = vector_env_step_s(256, args.vector_steps)
    return res


def vector_env_step_s(k: int, steps: int, seed: int = 0) -> float:
    """Median time of one step of the runner's K CartPole-v0 environments alone (gymnasium's own
    vectorised CartPole, random actions; finished sub-envs are started again untimed): the part of a
    closed-loop step that no backend can shorten."""
    from dsqn_sdk.runner.environment import make_vector_task
    from dsqn_sdk.tasks import env_factory

    envs = make_vector_task("CartPole-v0", env_factory("CartPole-v0"), k)
    rng = np.random.default_rng(seed)
    times = []
    try:
        envs.start([seed + j for j in range(k)])
        for n in range(steps):
            actions = rng.integers(0, 2, size=k)
            t0 = time.perf_counter()
            _, _, terminated, truncated = envs.step(actions)
            times.append(time.perf_counter() - t0)
            done = terminated | truncated
            if done.any():
                envs.start([seed + k * (n + 1) + j if d else None for j, d in enumerate(done)])
    finally:
        envs.close()
    return float(np.median(times))


def bench_width(args, have_jax: bool) -> dict:
    from dsqn_backends.emulator import EmulatorBackend
    from dsqn_sdk.encoding import Encoder

    w = args.width
    shape = dict(SHAPES["cartpole"], sizes=(8, w, w, 2))
    obs = rollout_observations(shape["env_id"], 1000)
    provisional = Encoder(generator="poisson", feature_scale=np.asarray(shape["feature_scale"], np.float64),
                          clip_max=1.0, T_sim=shape["T_sim"])
    calib = np.stack([provisional.raster(o, 0, 0, i) for i, o in enumerate(obs[:200])])
    model = random_model_at_rate(shape, calib)
    enc = Encoder.for_model(model)
    rasters = np.stack([enc.raster(o, 1, 0, i) for i, o in enumerate(obs)])
    emu = EmulatorBackend()
    emu.prepare(model)
    rec = emu.infer_batch(rasters[:200], record=("spikes",))
    density = sum(int(s.sum()) for s in rec.spikes[1:]) / sum(s.size for s in rec.spikes[1:])
    peers = peer_fns(model, have_jax)
    peers.pop("snnTorch")
    agreement = check_agreement(model, rasters[:100], peers)
    batch = np.ascontiguousarray(np.resize(rasters, (args.width_batch,) + rasters.shape[1:]))
    many = {"emulator": lambda: emu.infer_batch(batch), **{p: (lambda f=f: f(batch)) for p, f in peers.items()}}
    cores: dict[str, float] = {}
    return {"shape": [8, w, w, 2], "hidden_density": density, "batch": args.width_batch, "agreement": agreement,
            "batch_s": interleaved_once(many, args.repeats, cores), "batch_cores": cores}


# ----------------------------------------------------------------------------- report
def verdict(value: float, target: float | None, higher: bool = True) -> str:
    if target is None:
        return ""
    ok = value >= target if higher else value <= target
    return f"{'met' if ok else 'NOT MET'} ({'>=' if higher else '<='} {target:,g})"


def table(results: dict) -> list[str]:
    rows = ["| figure | implementation | value | emulator / it | target |", "|---|---|---|---|---|"]

    def add(figure, values: dict, unit: str, per_second: bool, target_key=None, ratio_key=None, own=None):
        emu = values["emulator"]
        for impl, v in values.items():
            shown = f"{v:,.0f} {unit}" if per_second else f"{v * 1e6:,.1f} {unit}"
            if impl == "emulator":
                rows.append(f"| {figure} | emulator | {shown} | | {own or ''} |")
                continue
            ratio = emu / v if per_second else v / emu
            target = TARGETS.get(ratio_key) if impl == "JAX LIF" and ratio_key else None
            rows.append(f"| {figure} | {impl} | {shown} | {ratio:,.2f}x | {verdict(ratio, target)} |")

    for name in ("cartpole", "acrobot"):
        r = results.get(name)
        if not r:
            continue
        label = f"{name} {r['shape']} T={r['T_sim']}"
        own = verdict(r["batch1_s"]["emulator"] * 1e6, TARGETS.get((name, "batch1_us")), higher=False)
        add(f"{label}, batch 1 (median per call)", r["batch1_s"], "us", False, ratio_key=(name, "batch1_vs_jax"),
            own=own)
        per_s = {k: r["batch"] / v for k, v in r["batch_s"].items()}
        add(f"{label}, batch {r['batch']:,} (inferences/s)", per_s, "/s", True, ratio_key=(name, "batch_vs_jax"),
            own=verdict(per_s["emulator"], TARGETS.get((name, "batch_per_s"))))
        rows.extend(silent_share(label, r))
    loop = results.get("loop")
    if loop:
        for k in (1, 256):
            own = verdict(loop[f"{k}_env"]["emulator"], TARGETS.get(("loop", f"{k}_env_per_s")))
            add(f"closed loop CartPole-v0, run_model, {k} env{'s' if k > 1 else ''} (env steps/s)",
                loop[f"{k}_env"], "/s", True, ratio_key=("loop", f"{k}_env_vs_jax"), own=own)
        rows.append("")
        rows.append("| closed loop, one control step (median) | implementation | whole step | inference | "
                    "the rest (env, encoding, runner) | inference, emulator / it |")
        rows.append("|---|---|---|---|---|---|")
        for k in (1, 256):
            splits = loop.get(f"{k}_env_step_split", {})
            for impl, split in splits.items():
                step, inf = split["step_s"], split["inference_s"]
                ratio = "" if impl == "emulator" else f"{inf / splits['emulator']['inference_s']:,.2f}x"
                rows.append(f"| {k} env{'s' if k > 1 else ''} | {impl} | {step * 1e6:,.1f} us | {inf * 1e6:,.1f} us | "
                            f"{(step - inf) * 1e6:,.1f} us | {ratio} |")
        rows.append("")
        rows += loop_ceiling(loop)
    width = results.get("width")
    if width:
        per_s = {k: width["batch"] / v for k, v in width["batch_s"].items()}
        add(f"width {width['shape']}, {width['hidden_density']:.0%} hidden density, batch {width['batch']:,} "
            "(inferences/s)", per_s, "/s", True, ratio_key=("width", "batch_vs_jax"))
    busy = {name: results[name]["batch_cores"] for name in ("cartpole", "acrobot", "width")
            if results.get(name, {}).get("batch_cores")}
    if busy:   # a figure above 1 means that implementation's threads also ran on another core
        rows += ["", "| batched calls | process CPU time / wall time, per implementation |", "|---|---|"]
        rows += [f"| {name} | " + ", ".join(f"{impl} {c:.2f}" for impl, c in cores.items()) + " |"
                 for name, cores in busy.items()]
    return rows


def silent_share(label: str, r: dict) -> list[str]:
    """The emulator's batch on silent rasters (no input spikes) against the same batch of real rasters."""
    pair = r.get("silent_batch_s")
    if not pair:
        return []
    return [f"| {label}, batch {r['batch']:,}, silent input (no spikes) | emulator | "
            f"{r['batch'] / pair['silent']:,.0f} /s | | {pair['silent'] / pair['emulator']:.0%} of the time "
            "of the batch above |"]


def loop_ceiling(loop: dict) -> list[str]:
    """What bounds the 256-env ratio to the JAX LIF: the vector env's step alone, the emulator inference
    the target needs with everything else as measured, and the ratio a free inference would give."""
    splits = loop.get("256_env_step_split", {})
    env_step = loop.get("256_env_vector_step_s")
    if env_step is None or "emulator" not in splits or "JAX LIF" not in splits:
        return []
    emulator, jax = splits["emulator"], splits["JAX LIF"]
    rest = emulator["step_s"] - emulator["inference_s"]
    if rest <= 0:   # the reported inference time covers the whole step: no share left to bound the ratio
        return [f"256 envs: gymnasium's vectorised CartPole step alone takes {env_step * 1e6:,.1f} us; the "
                "emulator's reported inference covers its whole step, so no bound is given.", ""]
    target = TARGETS[("loop", "256_env_vs_jax")]
    needed = jax["step_s"] / target - rest
    return [f"256 envs: gymnasium's vectorised CartPole step alone takes {env_step * 1e6:,.1f} us of the emulator "
            f"step's {rest * 1e6:,.1f} us outside inference. {target:g}x the JAX LIF's step needs an emulator "
            f"inference of at most {needed * 1e6:,.1f} us (measured {emulator['inference_s'] * 1e6:,.1f} us); "
            f"an inference that cost nothing would give {jax['step_s'] / rest:,.2f}x.", ""]


def versions(have_jax: bool) -> str:
    import snntorch
    import torch

    parts = [machine()]
    if have_jax:
        import jax
        import jaxlib

        parts.append(f"jax {jax.__version__}, jaxlib {jaxlib.__version__}")
        if have_spyx():
            import flax
            import spyx

            parts.append(f"spyx {spyx.__version__}, flax {flax.__version__}")
        else:
            parts.append("spyx not installed (pip install spyx): spyx peer skipped")
    else:
        parts.append("jax not installed (pip install 'dsqn-sdk[bench]'): JAX peer skipped")
    parts.append(f"XLA_FLAGS={os.environ.get('XLA_FLAGS')!r}; torch threads {torch.get_num_threads()}; "
                 f"snntorch {snntorch.__version__}")
    return "; ".join(parts)


def pin_to_cpu(choice: str) -> str:
    """Pin this process's threads (those running now and, inherited, those started later) to one CPU:
    ``choice`` a CPU number, or "first" for the lowest CPU the process may run on; "any" leaves the
    affinity alone. Returns what was done, for the report."""
    if choice == "any" or not hasattr(os, "sched_setaffinity"):
        return "not pinned to a CPU"
    allowed = os.sched_getaffinity(0)
    if choice == "first":
        cpu = min(allowed)
    elif choice.isdigit() and int(choice) in allowed:
        cpu = int(choice)
    else:
        raise SystemExit(f"--cpu {choice}: give 'first', 'any' or one of the CPUs this process may use: "
                         f"{', '.join(map(str, sorted(allowed)))}")
    for tid in os.listdir("/proc/self/task") if os.path.isdir("/proc/self/task") else [0]:
        try:
            os.sched_setaffinity(int(tid), {cpu})
        except ProcessLookupError:   # a thread that ended since the listing
            pass
    return f"pinned to CPU {cpu}"


def positive_int(text: str) -> int:
    """argparse type of the counts and sizes: an integer of at least 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, not {text!r}")
    return value


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run (a smoke check, not figures to quote)")
    ap.add_argument("--calls", type=positive_int, default=5000, help="timed batch-1 calls of the emulator and JAX")
    ap.add_argument("--torch-calls", type=positive_int, default=300, help="timed batch-1 calls of the torch peers")
    ap.add_argument("--batch", type=positive_int, default=10_000)
    ap.add_argument("--repeats", type=positive_int, default=5, help="interleaved repeats of each batched / loop figure")
    ap.add_argument("--loop-episodes-1", type=positive_int, default=32)
    ap.add_argument("--loop-episodes-256", type=positive_int, default=512)
    ap.add_argument("--vector-steps", type=positive_int, default=2000,
                    help="timed steps of the 256 environments alone (the loop's env share)")
    ap.add_argument("--width", type=positive_int, default=1024)
    ap.add_argument("--width-batch", type=positive_int, default=1000)
    ap.add_argument("--parts", default="cartpole,acrobot,loop,width")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ap.add_argument("--cpu", default="first",
                    help="CPU to pin the process to: a number, 'first' (default: the lowest allowed) or 'any'")
    args = ap.parse_args()
    pinned = pin_to_cpu(args.cpu)
    if args.quick:
        args.calls, args.torch_calls, args.batch, args.repeats = 300, 20, 500, 2
        args.loop_episodes_1, args.loop_episodes_256, args.width, args.width_batch = 2, 256, 128, 100
        args.vector_steps = 200
    try:
        import torch

        torch.set_num_threads(1)
        import jax  # noqa: F401
        have_jax = True
    except ImportError:
        have_jax = False
    load_start = os.getloadavg()[0]
    print("machine:", versions(have_jax) + f"; {pinned}")
    results: dict = {}
    parts = args.parts.split(",")
    for name in ("cartpole", "acrobot"):
        if name in parts:
            results[name] = bench_shape(name, args, have_jax)
            print(f"{name}: peers agree with the emulator: {results[name]['agreement']}")
    if "loop" in parts:
        results["loop"] = bench_loop(args, have_jax)
    if "width" in parts:
        results["width"] = bench_width(args, have_jax)
        print(f"width: peers agree with the emulator: {results['width']['agreement']}")
    load_end = os.getloadavg()[0]
    print(f"\n1-minute load average: {load_start:.2f} at start, {load_end:.2f} at end")
    print("\n".join(table(results)))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": versions(have_jax), "cpu": pinned, "load_average_1min": [load_start, load_end],
                       "results": results}, f, indent=2)


if __name__ == "__main__":
    main()
