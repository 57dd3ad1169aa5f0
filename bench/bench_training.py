"""DQN updates per second: the fast training path vs the straightforward snnTorch module loop.

Same network (gain-2 init, same weights), same replay batch (batch 128, regular-coded
observations), same update (online forward + BPTT + target forward + Adam step), both shapes
of the paper. The two paths alternate in short rounds so background load hits both alike;
the best round of each is reported, with the ratio.

    OMP_NUM_THREADS=1 python bench/bench_training.py [--rounds 8] [--updates 5]
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np
import torch

from dsqn_sdk.torch_dsqn import DSQNConfig
from dsqn_sdk.training.agent import DQNAgent
from dsqn_sdk.training.batch_encoding import encoder_for

SHAPES = {
    "CartPole-v0 [8,64,64,2] T=10": ([8, 64, 64, 2], 10, [2.4, 3.0, 0.21, 3.0]),
    "Acrobot-v1 [12,256,256,3] T=20": ([12, 256, 256, 3], 20, [1, 1, 1, 1, 4 * np.pi, 9 * np.pi]),
}


def make_batch(n_obs: int, batch: int, seed: int):
    rng = np.random.default_rng(seed)
    obs = rng.normal(0, 0.5, (batch, n_obs)).astype(np.float32)
    nxt = obs + rng.normal(0, 0.05, (batch, n_obs)).astype(np.float32)
    act = rng.integers(0, 2, batch)
    rew = np.ones(batch, dtype=np.float32)
    term = (rng.random(batch) < 0.05).astype(np.float32)
    return obs, act, rew, nxt, term


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--updates", type=int, default=5, help="updates per round")
    ap.add_argument("--batch", type=int, default=128)
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    print(f"torch {torch.__version__}, 1 thread, batch {args.batch}; best of {args.rounds} rounds x "
          f"{args.updates} updates")
    print(f"{'shape':34s} {'snnTorch loop upd/s':>20s} {'fast path upd/s':>16s} {'ratio':>7s}")
    for name, (sizes, T, scale) in SHAPES.items():
        cfg = DSQNConfig(env_id=name.split()[0], layer_sizes=sizes, T_sim=T, feature_scale=scale)
        enc = encoder_for("regular", scale, 1.0, T)
        agents = {}
        for fast in (False, True):
            agents[fast] = DQNAgent(cfg, enc, lr=1e-3, gamma=0.999, loss="mse", double_dqn=False, grad_clip=None,
                                    fast_path=fast, init="gain", init_gain=2.0,
                                    torch_generator=torch.Generator().manual_seed(0))
        agents[True].online.load_state_dict(agents[False].online.state_dict())
        agents[True].target = copy.deepcopy(agents[False].target)
        batch = make_batch(len(scale), args.batch, 0)
        batch = (batch[0], np.minimum(batch[1], sizes[-1] - 1), *batch[2:])
        for agent in agents.values():  # warm-up (numba compile / caches)
            agent.update(*batch)
        best = {False: float("inf"), True: float("inf")}
        for _ in range(args.rounds):
            for fast, agent in agents.items():
                t0 = time.perf_counter()
                for _ in range(args.updates):
                    agent.update(*batch)
                best[fast] = min(best[fast], (time.perf_counter() - t0) / args.updates)
        slow_ups, fast_ups = 1 / best[False], 1 / best[True]
        print(f"{name:34s} {slow_ups:20.1f} {fast_ups:16.1f} {fast_ups / slow_ups:6.1f}x")


if __name__ == "__main__":
    main()
