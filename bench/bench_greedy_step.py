"""Time of one greedy acting step of qsnn train (encode + forward + argmax), per network tick.

The floor of ``qsnn train``'s time-limit check (dsqn_sdk.training.budget.MIN_TICK_SECONDS, 1 us per
tick) is set against this figure: the task defaults of CartPole-v0 and Acrobot-v1, one torch thread,
the best of several rounds.

    OMP_NUM_THREADS=1 python bench/bench_greedy_step.py [--rounds 5] [--steps 200]
"""

from __future__ import annotations

import argparse
import time

import torch

from dsqn_sdk.tasks import make_env
from dsqn_sdk.training.agent import DQNAgent, encode_one
from dsqn_sdk.training.batch_encoding import encoder_for
from dsqn_sdk.training.budget import MIN_TICK_SECONDS
from dsqn_sdk.training.config import TrainConfig, resolve_config


def seconds_per_step(env_id: str, rounds: int, steps: int) -> tuple[float, int]:
    """(best seconds per greedy step over ``rounds`` rounds of ``steps`` steps, T_sim)."""
    env = make_env(env_id)
    cfg, net_cfg = resolve_config(TrainConfig(env_id=env_id), env)
    encoder = encoder_for(cfg.generator, cfg.feature_scale, cfg.clip_max, cfg.T_sim)
    agent = DQNAgent(net_cfg, encoder, lr=cfg.lr, gamma=cfg.gamma, loss=cfg.loss, double_dqn=cfg.double_dqn,
                     grad_clip=cfg.grad_clip, fast_path=cfg.fast_path, init=cfg.init, init_gain=cfg.init_gain,
                     torch_generator=torch.Generator().manual_seed(0))
    obs, _ = env.reset(seed=0)
    env.close()
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for i in range(steps):
            agent.greedy_action(encode_one(encoder, obs, 0, 0, i))
        best = min(best, (time.perf_counter() - t0) / steps)
    return best, cfg.T_sim


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=200, help="greedy steps per round")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, 1 thread; best of {args.rounds} rounds x {args.steps} steps")
    for env_id in ("CartPole-v0", "Acrobot-v1"):
        step, t_sim = seconds_per_step(env_id, args.rounds, args.steps)
        print(f"{env_id}: {step * 1e6:.0f} us per greedy step, {step / t_sim * 1e6:.1f} us per tick (T_sim "
              f"{t_sim}), {step / t_sim / MIN_TICK_SECONDS:.0f}x the check's floor")


if __name__ == "__main__":
    main()
