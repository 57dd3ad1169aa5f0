"""Greedy evaluation of a DSQN on its gymnasium task (epsilon = 0, fresh reset seeds)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..encoding import Encoder
from ..tasks import make_env
from ..torch_dsqn import DSQN, load_checkpoint
from .batch_encoding import encoder_for
from .fast_forward import fast_q_values, supports_fast_path

FINAL_EVAL_SEED_BASE = 2 * 10**9  # disjoint from training (seed * 1e6 + episode) and periodic evaluation (1e9 + ...)


@torch.no_grad()
def greedy_returns(net: DSQN, encoder: Encoder, env, seeds: list[int], key_seed: int) -> list[float]:
    """One greedy episode per reset seed; the raster of step t is ``encoder.raster(obs, key_seed, seed, t)``."""
    fast = supports_fast_path(net)[0]
    returns = []
    for s in seeds:
        obs, _ = env.reset(seed=int(s))
        total, t, done = 0.0, 0, False
        while not done:
            raster = torch.from_numpy(encoder.raster(obs, seed=key_seed, episode=int(s), step=t))[None]
            q = fast_q_values(net, raster) if fast else net(raster)
            obs, r, term, trunc, _ = env.step(int(torch.argmax(q[0]).item()))
            total += float(r)
            t += 1
            done = term or trunc
        returns.append(total)
    return returns


def evaluate_checkpoint(path: str | Path, episodes: int = 100, seed: int = 0) -> dict:
    """Mean/std/min/max greedy return of a model.pt over ``episodes`` fresh seeds."""
    torch.set_flush_denormal(True)
    net, _ = load_checkpoint(str(path))
    cfg = net.cfg
    env = make_env(cfg.env_id)
    try:
        seeds = list(range(FINAL_EVAL_SEED_BASE + seed * 10**6, FINAL_EVAL_SEED_BASE + seed * 10**6 + episodes))
        rets = greedy_returns(net, encoder_for(cfg.generator, cfg.feature_scale, cfg.clip_max, cfg.T_sim),
                              env, seeds, seed)
    finally:
        env.close()
    return {"episodes": episodes, "mean": float(np.mean(rets)), "std": float(np.std(rets)),
            "min": float(np.min(rets)), "max": float(np.max(rets)), "first_seed": seeds[0]}
