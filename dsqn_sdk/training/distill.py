"""Distil a float Q-network into a DSQN: policy distillation (Rusu et al. 2016) with DAgger (Ross et al. 2011).

Round 0 collects the states the teacher visits (epsilon-greedy); each later round adds the states
the *student* visits when it acts (so it learns to recover from its own mistakes). Every state is
labelled with the teacher's Q-values (or the lookahead's, :mod:`.lookahead`), and the student is
fitted to all states so far by one of two losses (``DistillConfig.loss``):

* ``q`` (default): loss = Huber(mean_a Q_s, mean_a Q_t) + w * Huber(Q_s - mean_a Q_s, Q_t - mean_a Q_t);
  the second term, the advantages, decides the action (w = ``advantage_weight``). The student's
  readout estimates the teacher's Q-values.
* ``policy``: policy distillation with a KL divergence (Rusu et al. 2016, their best variant),
  loss = KL(softmax(Q_t / tau) || softmax(y_s)) + c * Huber(mean_a y_s, 0), tau = :data:`POLICY_TEMPERATURE`.
  The loss is least at y_s = (Q_t - mean_a Q_t) / tau: action preferences, centred on 0 by the second
  term (c = :data:`POLICY_CENTRING`). The decoder's argmax is all that is deployed, and
  differences 1 / tau times the Q-values' with no common offset keep more of the readout's 8-bit range
  for the decision. The readout is then no longer an estimate of Q. The student's
input rasters come from its own encoder: for ``poisson`` a fresh draw per use, so the student
learns Q-values that hold under the encoding noise it will see when deployed.
After each round the student plays greedy episodes on held-out selection seeds with the
deployment encoding (the key stream of :meth:`dsqn_sdk.encoding.Encoder.raster`); the best
round's weights are kept.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Literal

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field

from ..encoding import Encoder
from ..torch_dsqn import DSQN
from .batch_encoding import batch_rasters
from .fast_forward import fast_q_values, supports_fast_path

if TYPE_CHECKING:
    from .budget import Deadline

DAGGER_SEED_OFFSET = 700_000
POLICY_TEMPERATURE = 0.1
"""tau of the ``policy`` loss, in the teacher's Q units (Acrobot's action gaps are about 0.1 to 2)"""
POLICY_CENTRING = 0.01


class DistillConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    rounds: int = Field(12, ge=1, le=10_000)
    episodes_per_round: int = Field(60, ge=1, le=100_000)
    epochs: int = Field(4, ge=1, le=1_000)
    lr: float = Field(1e-3, gt=0, le=1)
    batch_size: int = Field(256, ge=1, le=65_536)
    teacher_eps: float = Field(0.1, ge=0, le=1)
    """epsilon of the teacher's round-0 episodes"""
    student_eps: float = Field(0.05, ge=0, le=1)
    """epsilon of the student's DAgger episodes"""
    advantage_weight: float = Field(10.0, ge=0)
    loss: Literal["q", "policy"] = "q"
    select_episodes: int = Field(100, ge=1, le=100_000)


@dataclass
class Episodes:
    """What a batch of episodes produced: returns, and every visited observation and simulator state."""

    returns: np.ndarray
    observations: np.ndarray
    states: np.ndarray | None


@dataclass
class DistillResult:
    best_state: dict[str, torch.Tensor]
    best_mean: float
    best_round: int
    rounds: list[dict] = field(default_factory=list)
    states_labelled: int = 0
    updates: int = 0
    """gradient updates of the student"""


def student_q(net: DSQN, encoder: Encoder, obs: np.ndarray, keys: list[tuple[int, int, int]] | None,
              generator: torch.Generator | None) -> torch.Tensor:
    """Q (B, A) of the student; ``keys`` (seed, episode, step) per row give the deployment rasters."""
    if keys is not None and encoder.stochastic:
        raster = torch.from_numpy(np.stack([encoder.raster(o, *k) for o, k in zip(obs, keys)]))
    else:
        raster = batch_rasters(encoder, obs, generator)
    return fast_q_values(net, raster) if supports_fast_path(net)[0] else net(raster)


def play(env_id: str, seeds: list[int], policy: Callable[[np.ndarray, list[tuple[int, int, int]]], np.ndarray],
         eps: float, rng: np.random.Generator, key_seed: int, keep_states: bool) -> Episodes:
    """Episodes stepped side by side; ``policy(obs (B, n), keys) -> Q (B, A)``; epsilon-greedy with ``eps``."""
    from ..tasks import make_env

    envs = [make_env(env_id) for _ in seeds]
    obs = [env.reset(seed=int(s))[0] for env, s in zip(envs, seeds)]
    returns, steps = np.zeros(len(envs)), [0] * len(envs)
    visited, states = [], []
    alive = list(range(len(envs)))
    try:
        while alive:
            batch = np.stack([obs[i] for i in alive])
            visited.append(batch)
            if keep_states:
                states.append(np.stack([np.asarray(envs[i].unwrapped.state, dtype=np.float64) for i in alive]))
            greedy = policy(batch, [(key_seed, int(seeds[i]), steps[i]) for i in alive]).argmax(axis=1)
            for j, i in enumerate(alive):
                action = int(rng.integers(envs[i].action_space.n)) if rng.random() < eps else int(greedy[j])
                obs[i], r, term, trunc, _ = envs[i].step(action)
                returns[i] += float(r)
                steps[i] += 1
                if term or trunc:
                    obs[i] = None
            alive = [i for i in alive if obs[i] is not None]
    finally:
        for env in envs:
            env.close()
    return Episodes(returns=returns, observations=np.concatenate(visited),
                    states=np.concatenate(states) if keep_states else None)


def distillation_loss(q: torch.Tensor, target: torch.Tensor, advantage_weight: float) -> torch.Tensor:
    """The ``q`` loss (module docstring)."""
    mean_q, mean_t = q.mean(dim=1, keepdim=True), target.mean(dim=1, keepdim=True)
    return F.smooth_l1_loss(mean_q, mean_t) + advantage_weight * F.smooth_l1_loss(q - mean_q, target - mean_t)


def policy_distillation_loss(y: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The ``policy`` loss (module docstring): readout ``y`` (B, A) against the teacher's Q (B, A)."""
    kl = F.kl_div(F.log_softmax(y, dim=1), F.softmax(target / POLICY_TEMPERATURE, dim=1), reduction="batchmean")
    mean_y = y.mean(dim=1)
    return kl + POLICY_CENTRING * F.smooth_l1_loss(mean_y, torch.zeros_like(mean_y))


def _loss(cfg: DistillConfig, y: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    if cfg.loss == "policy":
        return policy_distillation_loss(y, target)
    return distillation_loss(y, target, cfg.advantage_weight)


def _fit(student: DSQN, encoder: Encoder, opt: torch.optim.Optimizer, obs: np.ndarray, target: torch.Tensor,
         cfg: DistillConfig, rng: np.random.Generator, generator: torch.Generator) -> tuple[float, int]:
    """(the last batch's loss, the number of gradient updates) of ``cfg.epochs`` passes over ``obs``."""
    loss = torch.tensor(float("nan"))
    updates = 0
    for _ in range(cfg.epochs):
        order = rng.permutation(len(obs))
        for k in range(0, len(obs), cfg.batch_size):
            idx = order[k:k + cfg.batch_size]
            loss = _loss(cfg, student_q(student, encoder, obs[idx], None, generator), target[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            updates += 1
    return float(loss.detach()), updates


def distill(teacher_q: Callable[[np.ndarray], np.ndarray], student: DSQN, encoder: Encoder, env_id: str,
            cfg: DistillConfig, *, seed: int, select_seeds: Callable[[int], list[int]],
            label_states: Callable[[np.ndarray], np.ndarray] | None = None, deadline: Deadline | None = None,
            stop_reward: float | None = None, on_event: Callable[[str, dict], None] | None = None) -> DistillResult:
    """Fit ``student`` to the teacher (module docstring); returns the best selection round's weights.

    ``teacher_q(obs) -> Q``; ``label_states(simulator states) -> Q``, if given, labels instead (the
    lookahead). ``select_seeds(round)`` gives the held-out seeds of a round's greedy episodes.
    Stops after ``cfg.rounds``, once ``deadline`` (:class:`~dsqn_sdk.training.budget.Deadline`) has passed or once a round's selection
    mean reaches ``stop_reward``.
    """
    rng = np.random.default_rng([seed, 4])
    generator = torch.Generator().manual_seed(seed * 7919 + 17)
    opt = torch.optim.Adam(student.parameters(), lr=cfg.lr)
    keep_states = label_states is not None
    t0 = time.perf_counter()

    def label(episodes: Episodes) -> np.ndarray:
        return label_states(episodes.states) if keep_states else teacher_q(episodes.observations)

    def act(obs, keys):
        with torch.no_grad():
            return student_q(student, encoder, obs, keys, generator).numpy()

    base = seed * 1_000_000 + DAGGER_SEED_OFFSET
    first = play(env_id, list(range(base, base + cfg.episodes_per_round)), lambda o, k: teacher_q(o),
                 cfg.teacher_eps, rng, seed, keep_states)
    observations, targets = [first.observations], [label(first)]
    result = DistillResult(best_state=copy.deepcopy(student.state_dict()), best_mean=-np.inf, best_round=-1)
    for rnd in range(cfg.rounds):
        if rnd > 0:
            start = base + (rnd + 1) * cfg.episodes_per_round
            new = play(env_id, list(range(start, start + cfg.episodes_per_round)), act, cfg.student_eps, rng,
                       seed, keep_states)
            observations.append(new.observations)
            targets.append(label(new))
        obs = np.concatenate(observations)
        loss, updates = _fit(student, encoder, opt, obs,
                             torch.as_tensor(np.concatenate(targets), dtype=torch.float32), cfg, rng, generator)
        result.updates += updates
        selection = play(env_id, select_seeds(rnd), act, 0.0, rng, seed, False)
        mean = float(selection.returns.mean())
        record = {"round": rnd, "states": int(len(obs)), "loss": loss, "select_mean": mean,
                  "select_std": float(selection.returns.std()), "wall_s": round(time.perf_counter() - t0, 2)}
        result.rounds.append(record)
        result.states_labelled = int(len(obs))
        if mean > result.best_mean:
            result.best_mean, result.best_round = mean, rnd
            result.best_state = copy.deepcopy(student.state_dict())
        if on_event:
            on_event("distill_round", record)
        if (deadline is not None and deadline.passed()) or \
                (stop_reward is not None and mean >= stop_reward):
            break
    return result
