"""Closed-loop throughput: CartPole-v0 on the emulator, one env vs a K-env vector, side by side.

    python bench/bench_closed_loop.py [--model cartpole] [--episodes 64] [--num-envs 64] [--repeats 3]
                                      [--vector-mode auto|native|sync|async]

Runs the same model, seeds and episodes once with ``num_envs=1`` and once with ``num_envs=K``,
``repeats`` times each (interleaved, best of each kept, so both see the same machine load), and
prints env steps per second of the control loop (model load and backend preparation excluded), the
ratio, and whether the vector run's per-episode rewards equal the single run's. ``--vector-mode`` picks
the K environments (``run_model(vector_mode=...)``: 'auto' is CartPole's own vectorised env).
Uses the shipped CartPole model; if it is not built yet, a hand-wired 8-64-64-2 controller that
balances for 200 steps stands in (said so in the output).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dsqn_sdk.format.build import build_model  # noqa: E402
from dsqn_sdk.models import shipped_model_path  # noqa: E402
from dsqn_sdk.runner import run_model  # noqa: E402

SINGLE_TARGET = 30_000
VECTOR_TARGET = 250_000   # with 256 envs


def stand_in_model():
    """A hand-wired CartPole-v0 controller with the paper's 8-64-64-2 shape ('current' input).

    Hidden layers 1 and 2 relay the 8 input channels through integrate-and-fire neurons (weight 127,
    threshold 126.5, beta 1); their other 56 neurons get random weights (work for the emulator, no
    say in the action); the readout pushes right when the pole angle plus its velocity is positive.
    It balances for the full 200 steps, so episodes are as long as a trained model's.
    """
    rng = np.random.default_rng(0)
    hidden = 64
    w1 = np.zeros((hidden, 8), np.int8)
    w1[np.arange(8), np.arange(8)] = 127
    w1[8:] = rng.integers(-20, 30, size=(hidden - 8, 8))
    w2 = np.zeros((hidden, hidden), np.int8)
    w2[np.arange(8), np.arange(8)] = 127
    w2[8:, 8:] = rng.integers(-20, 30, size=(hidden - 8, hidden - 8))
    w3 = np.zeros((2, hidden), np.int8)
    w3[1, 4:8] = [40, -40, 40, -40]   # channels 4..7: pole angle +/-, pole angular velocity +/-
    w3[0, :8] = -w3[1, :8]
    return build_model([w1, w2, w3], [126.5, 126.5], betas=[1.0, 1.0, 1.0], env_id="CartPole-v0",
                       feature_scale=[2.4, 3.0, 0.21, 3.0], T_sim=10, generator="current")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="cartpole", help="a .qsnn path or shipped name")
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--vector-mode", default="auto", choices=["auto", "native", "sync", "async"])
    args = ap.parse_args()

    model, label = args.model, args.model
    if args.model == "cartpole" and shipped_model_path("cartpole").exists():
        label = f"shipped cartpole.qsnn ({shipped_model_path('cartpole')})"
    elif args.model == "cartpole":
        model, label = stand_in_model(), "hand-wired 8-64-64-2 stand-in (shipped cartpole.qsnn not built yet)"
    run_model(model, "emulator", episodes=2, num_envs=2, seed=args.seed)   # JIT warm-up
    best = {1: 0.0, args.num_envs: 0.0}
    rewards = {}
    steps = {}
    for _ in range(args.repeats):
        for k in best:
            t0 = time.perf_counter()
            rep = run_model(model, "emulator", episodes=args.episodes, num_envs=k, seed=args.seed,
                            vector_mode=args.vector_mode)
            wall = time.perf_counter() - t0
            best[k] = max(best[k], rep.summary.env_steps_per_s)
            rewards[k] = [e.reward for e in rep.episodes]
            steps[k] = (rep.summary.total_steps, wall, rep.summary.mean_reward)
    single, vec = best[1], best[args.num_envs]
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; "
          f"model: {label}; backend: emulator; {args.episodes} episodes of CartPole-v0, best of {args.repeats}; "
          f"vector mode {args.vector_mode}")
    print(f"{'num_envs':>9} {'env steps':>10} {'mean reward':>12} {'env steps/s':>12}")
    for k, rate in ((1, single), (args.num_envs, vec)):
        print(f"{k:>9} {steps[k][0]:>10} {steps[k][2]:>12.2f} {rate:>12,.0f}")
    print(f"speed-up num_envs={args.num_envs} vs 1: {vec / single:.1f}x")
    print(f"targets: 1 env >= {SINGLE_TARGET:,} steps/s: {'met' if single >= SINGLE_TARGET else 'NOT met'} "
          f"({single:,.0f}); 256 envs >= {VECTOR_TARGET:,} steps/s: "
          + (f"{'met' if vec >= VECTOR_TARGET else 'NOT met'} ({vec:,.0f})" if args.num_envs == 256
             else "not measured (run with --num-envs 256)"))
    print(f"per-episode rewards identical between the two runs: {rewards[1] == rewards[args.num_envs]}")


if __name__ == "__main__":
    main()
