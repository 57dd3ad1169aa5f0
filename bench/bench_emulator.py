"""Emulator speed, side by side with snnTorch, for the CartPole and Acrobot shapes.

    python bench/bench_emulator.py [--calls 10000] [--batch 10000] [--torch-calls 300] [--json out.json]

For each shape — CartPole [8,64,64,2] / T = 10 and Acrobot [12,256,256,3] / T = 20 — in one run:

* emulator batch-1 ``infer`` on a raster and on spike lists: median and p95 of ``--calls`` calls,
  each timed on its own with ``time.perf_counter_ns`` (the whole call, input checks and result
  packaging included), after a warm-up;
* the full step observation -> action: ``Encoder.raster`` (seeded poisson) + ``infer`` + ``decode_action``;
* batched throughput: ``infer_batch`` of ``--batch`` rasters, best of 5, in inferences per second, on
  one thread (the default) and with ``batch_threads`` = all of numba's threads; the one-thread figure
  also per second of this process's CPU time (``time.process_time``), which shows what the wall-clock
  figure loses to other jobs on a shared machine;
* the NumPy engine (the fallback) batch-1 median, for scale;
* snnTorch: an ``nn.Linear`` + ``snn.Leaky`` network with the same weights on the same spikes, batch 1,
  ``torch.no_grad``, one thread; its outputs are checked equal to the emulator's before timing;
* the ratios snnTorch / emulator, against the targets (CartPole infer <= 20 us, full step <= 50 us,
  >= 50x snnTorch; Acrobot infer <= 150 us, >= 20x snnTorch; batched CartPole >= 300,000/s).

Models: the shipped model of that name when it exists and has the shape, otherwise a random int8
model whose thresholds are set so that about 20 % of hidden neurons fire per tick (said so in the
output). Inputs: observations from random-action rollouts of the gymnasium environment. Everything runs
on one thread; run it with ``nice`` on a shared machine and compare figures of the same run only.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

SHAPES = {
    "cartpole": dict(env_id="CartPole-v0", sizes=(8, 64, 64, 2), T_sim=10, feature_scale=[2.4, 3.0, 0.21, 3.0]),
    "acrobot": dict(env_id="Acrobot-v1", sizes=(12, 256, 256, 3), T_sim=20,
                    feature_scale=[1.0, 1.0, 1.0, 1.0, 12.57, 28.27]),
}
TARGETS = {
    "cartpole": dict(infer_us=20.0, step_us=50.0, speedup=50.0, batch_per_s=300_000.0),
    "acrobot": dict(infer_us=150.0, step_us=None, speedup=20.0, batch_per_s=None),
}
TARGET_RATE = 0.2


def rollout_observations(env_id: str, n: int, seed: int = 0) -> np.ndarray:
    """n observations from random-action episodes of the environment."""
    import gymnasium as gym

    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    while len(out) < n:
        out.append(np.asarray(obs, dtype=np.float64))
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
        if terminated or truncated:
            obs, _ = env.reset(seed=int(rng.integers(1 << 31)))
    env.close()
    return np.array(out)


def hidden_rate(model, rasters) -> float:
    from dsqn_backends.emulator import EmulatorBackend

    backend = EmulatorBackend()
    backend.prepare(model)
    res = backend.infer_batch(rasters, record=("spikes",))
    fired = sum(int(s.sum()) for s in res.spikes[1:])
    return fired / sum(s[:, :model.T_sim].size for s in res.spikes[1:])


def random_model_at_rate(shape: dict, rasters: np.ndarray, seed: int = 0):
    """Random int8 weights; one threshold multiplier searched so that ~20 % of hidden neurons fire."""
    from dsqn_sdk.format.build import build_model

    rng = np.random.default_rng(seed)
    sizes = shape["sizes"]
    weights = [np.clip(rng.normal(5, 40, size=(b, a)), -128, 127).astype(np.int8)
               for a, b in zip(sizes[:-1], sizes[1:])]

    def build(theta):
        return build_model(weights, [theta] * (len(sizes) - 2), env_id=shape["env_id"],
                           feature_scale=shape["feature_scale"], T_sim=shape["T_sim"], generator="poisson")

    lo, hi = 1.0, 4096.0
    for _ in range(20):  # geometric bisection: the rate falls as theta grows
        mid = (lo * hi) ** 0.5
        if hidden_rate(build(mid), rasters[:200]) > TARGET_RATE:
            lo = mid
        else:
            hi = mid
    return build((lo * hi) ** 0.5)


def load_model(name: str, shape: dict, rasters_for_calibration):
    from dsqn_sdk.format import read_qsnn
    from dsqn_sdk.models import shipped_model_path

    try:
        path = shipped_model_path(name)
        if path.exists():
            model = read_qsnn(path)
            if tuple(model.layer_sizes) == shape["sizes"] and model.T_sim == shape["T_sim"]:
                return model, f"shipped {path.name}"
    except Exception as exc:  # a half-built shipped model must not stop the benchmark
        print(f"  (shipped {name} model not usable: {exc})")
    return random_model_at_rate(shape, rasters_for_calibration), "random int8 (~20 % hidden rate)"


def snntorch_batched_network(model):
    """nn.Linear + snn.Leaky with the model's weights, thresholds, betas, resets and reset_delay:
    forward(rasters (T, B, n_in) tensor) -> readout membrane (B, n_actions), tick by tick."""
    import snntorch as snn
    import torch
    import torch.nn as nn

    fcs, lifs = nn.ModuleList(), nn.ModuleList()
    last = len(model.layers) - 1
    for k, layer in enumerate(model.layers):
        fc = nn.Linear(layer.n_in, layer.n_out, bias=layer.bias is not None)
        with torch.no_grad():
            fc.weight.copy_(torch.tensor(layer.weight, dtype=torch.float32))
            if layer.bias is not None:
                fc.bias.copy_(torch.tensor(layer.bias))
        fcs.append(fc)
        lifs.append(snn.Leaky(beta=torch.tensor(layer.beta), threshold=torch.tensor(layer.threshold),
                              reset_mechanism="none" if k == last else layer.meta.reset,
                              reset_delay=model.metadata.timing.reset_delay))

    def forward(rasters: "torch.Tensor") -> "torch.Tensor":
        mems = [torch.zeros(rasters.shape[1], fc.out_features) for fc in fcs]
        for t in range(rasters.shape[0]):
            x = rasters[t]
            for k in range(len(fcs)):
                spk, mems[k] = lifs[k](fcs[k](x), mems[k])
                x = spk
        return mems[-1]

    return forward


def snntorch_network(model):
    """As :func:`snntorch_batched_network` for one raster (T, n_in) -> readout (n_actions,)."""
    batched = snntorch_batched_network(model)
    return lambda raster: batched(raster[:, None])[0]


def percentiles(samples_ns: list[int]) -> tuple[float, float]:
    a = np.asarray(samples_ns, dtype=np.float64) / 1e3
    return float(np.median(a)), float(np.percentile(a, 95))


def time_calls(fn, args_list, calls: int, warmup: int = 200) -> list[int]:
    n = len(args_list)
    for i in range(warmup):
        fn(args_list[i % n])
    out = []
    clock = time.perf_counter_ns
    for i in range(calls):
        a = args_list[i % n]
        t0 = clock()
        fn(a)
        out.append(clock() - t0)
    return out


def bench_shape(name: str, args) -> dict:
    import numba
    import torch

    from dsqn_backends.emulator import EmulatorBackend
    from dsqn_sdk.decoding import decode_action
    from dsqn_sdk.encoding import Encoder
    from dsqn_sdk.spikes import raster_to_spike_lists

    torch.set_num_threads(1)
    shape = SHAPES[name]
    obs = rollout_observations(shape["env_id"], 2000)
    provisional = Encoder(generator="poisson", feature_scale=np.asarray(shape["feature_scale"], np.float64),
                          clip_max=1.0, T_sim=shape["T_sim"])
    calib = np.stack([provisional.raster(o, 0, 0, i) for i, o in enumerate(obs[:200])])
    model, origin = load_model(name, shape, calib)
    encoder = Encoder.for_model(model)
    rasters = np.stack([encoder.raster(o, 1, 0, i) for i, o in enumerate(obs)])
    if model.metadata.encoding.generator == "current":
        spike_lists = None
    else:
        spike_lists = [raster_to_spike_lists(r) for r in rasters[:1000]]
    rate = hidden_rate(model, rasters[:500])
    mode = model.metadata.timing.mode
    print(f"\n{name}: {model.layer_sizes} T_sim={model.T_sim} mode={mode} generator="
          f"{model.metadata.encoding.generator}; model: {origin}; hidden spike rate {rate:.1%}")

    backend = EmulatorBackend(engine="numba")
    backend.prepare(model)
    numpy_backend = EmulatorBackend(engine="numpy")
    numpy_backend.prepare(model)
    res = {"shape": list(model.layer_sizes), "T_sim": model.T_sim, "mode": mode, "model": origin,
           "hidden_rate": rate}

    res["infer_raster_us"] = percentiles(time_calls(backend.infer, list(rasters[:1000]), args.calls))
    if spike_lists is not None:
        res["infer_spike_lists_us"] = percentiles(time_calls(backend.infer, spike_lists, args.calls))

    def full_step(i):
        raster = encoder.raster(obs[i], 1, 0, i)
        return decode_action(backend.infer(raster).output)

    res["full_step_us"] = percentiles(time_calls(full_step, list(range(len(obs))), args.calls))
    res["numpy_engine_infer_us"] = percentiles(time_calls(numpy_backend.infer, list(rasters[:1000]),
                                                          max(200, args.calls // 20), warmup=20))

    batch = np.ascontiguousarray(np.resize(rasters, (args.batch,) + rasters.shape[1:]))
    backend.infer_batch(batch[:100])
    wall, cpu = zip(*(_timed_wall_cpu(lambda: backend.infer_batch(batch)) for _ in range(5)))
    res["batch_per_s"] = args.batch / min(wall)  # default: one thread
    res["batch_per_cpu_s"] = args.batch / min(cpu)
    res["batch_size"] = args.batch
    res["batch_threads"] = numba.config.NUMBA_NUM_THREADS
    threaded = EmulatorBackend(engine="numba", batch_threads=res["batch_threads"])
    threaded.prepare(model)
    threaded.infer_batch(batch[:100])
    best = min(_timed(lambda: threaded.infer_batch(batch)) for _ in range(5))
    res["batch_all_threads_per_s"] = args.batch / best

    forward = snntorch_network(model)
    traster = [torch.tensor(r) for r in rasters[:args.torch_calls]]
    if mode == "snntorch":  # same network, same spikes: the outputs must agree before timing means anything
        with torch.no_grad():
            for r, tr in zip(rasters[:50], traster[:50]):
                ref = forward(tr).numpy()
                got = backend.infer(r).output
                assert np.allclose(got, ref, rtol=0, atol=1e-5 * max(1.0, float(np.abs(ref).max()))), (got, ref)
    with torch.no_grad():
        res["snntorch_forward_us"] = percentiles(time_calls(forward, traster, args.torch_calls, warmup=20))
    res["speedup_vs_snntorch"] = res["snntorch_forward_us"][0] / res["infer_raster_us"][0]
    if spike_lists is not None:
        res["speedup_vs_snntorch_spike_lists"] = res["snntorch_forward_us"][0] / res["infer_spike_lists_us"][0]
    return res


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _timed_wall_cpu(fn) -> tuple[float, float]:
    """Wall-clock and this process's CPU time of one call (they differ when other jobs take the cores)."""
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def verdict(value: float, target: float | None, higher_is_better: bool) -> str:
    if target is None:
        return ""
    ok = value >= target if higher_is_better else value <= target
    return f"{'met' if ok else 'NOT MET'} (target {'>=' if higher_is_better else '<='} {target:g})"


def print_table(results: dict) -> None:
    print("\n| shape | figure | median | p95 | target |")
    print("|---|---|---|---|---|")
    for name, r in results.items():
        t = TARGETS[name]
        label = f"{name} {r['shape']} T={r['T_sim']}"
        rows = [("emulator infer, raster (us)", r["infer_raster_us"],
                 verdict(r["infer_raster_us"][0], t["infer_us"], False))]
        if "infer_spike_lists_us" in r:
            rows.append(("emulator infer, spike lists (us)", r["infer_spike_lists_us"],
                         verdict(r["infer_spike_lists_us"][0], t["infer_us"], False)))
        rows += [
            ("full step obs -> action (us)", r["full_step_us"], verdict(r["full_step_us"][0], t["step_us"], False)),
            ("NumPy engine infer (us)", r["numpy_engine_infer_us"], ""),
            ("snnTorch forward, same spikes (us)", r["snntorch_forward_us"], ""),
        ]
        for fig, (med, p95), v in rows:
            print(f"| {label} | {fig} | {med:,.1f} | {p95:,.1f} | {v} |")
        print(f"| {label} | speed-up vs snnTorch (raster) | {r['speedup_vs_snntorch']:,.0f}x | | "
              f"{verdict(r['speedup_vs_snntorch'], t['speedup'], True)} |")
        if "speedup_vs_snntorch_spike_lists" in r:
            print(f"| {label} | speed-up vs snnTorch (spike lists) | {r['speedup_vs_snntorch_spike_lists']:,.0f}x | | "
                  f"{verdict(r['speedup_vs_snntorch_spike_lists'], t['speedup'], True)} |")
        print(f"| {label} | batched infer_batch({r['batch_size']:,}), 1 thread (default) | "
              f"{r['batch_per_s']:,.0f} /s | | {verdict(r['batch_per_s'], t['batch_per_s'], True)} |")
        print(f"| {label} | batched infer_batch({r['batch_size']:,}), 1 thread, per CPU-second of this process | "
              f"{r['batch_per_cpu_s']:,.0f} /s | | (for scale on a shared machine) |")
        print(f"| {label} | batched infer_batch({r['batch_size']:,}), batch_threads={r['batch_threads']} | "
              f"{r['batch_all_threads_per_s']:,.0f} /s | | "
              f"{verdict(r['batch_all_threads_per_s'], t['batch_per_s'], True)} |")


def machine() -> str:
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",)
    import numba
    import snntorch
    import torch

    return (f"{cpu}, {os.cpu_count()} logical CPUs, load average {load[0]:.2f} at start; "
            f"Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, "
            f"torch {torch.__version__}, snntorch {snntorch.__version__}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=10_000, help="timed batch-1 calls per figure (>= 10,000)")
    ap.add_argument("--batch", type=int, default=10_000, help="batch size of the throughput figure")
    ap.add_argument("--torch-calls", type=int, default=300, help="timed snnTorch forwards per shape")
    ap.add_argument("--shapes", default="cartpole,acrobot")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    print("machine:", machine())
    results = {name: bench_shape(name, args) for name in args.shapes.split(",")}
    print_table(results)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": machine(), "results": results}, f, indent=2)


if __name__ == "__main__":
    main()
