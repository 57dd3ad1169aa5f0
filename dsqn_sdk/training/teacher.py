"""A float (non-spiking) DQN teacher for distillation into a DSQN (``qsnn train --method distill``).

The teacher is a dueling MLP trained with the DQN refinements that are standard on these tasks:
double DQN targets (van Hasselt et al. 2016), a dueling head (Wang et al. 2016), n-step returns
(Sutton 1988; Hessel et al. 2018), Polyak-averaged target weights (Lillicrap et al. 2016), the Huber
loss, gradient-norm clipping and a linear epsilon schedule. It acts on the raw observation, so
it learns in minutes on a CPU; the spiking student then learns its Q-values (:mod:`.distill`).

Seeds: training episode e resets with ``seed * 1_000_000 + 500_000 + e`` (disjoint from the
DQN loop's training seeds, the periodic evaluation seeds ``10**9 + ...`` and the final
evaluation seeds ``2 * 10**9 + ...``); evaluation round k uses ``10**9 + seed * 1_000_000 +
900_000 + k * eval_episodes + i``.
"""

from __future__ import annotations

import copy
import time
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field

if TYPE_CHECKING:
    from .budget import Deadline

TEACHER_SEED_OFFSET = 500_000
TEACHER_EVAL_OFFSET = 900_000


class TeacherConfig(BaseModel):
    """Settings of the float DQN teacher (defaults: a standard DQN set-up for CartPole and Acrobot)."""

    model_config = ConfigDict(extra="forbid")

    hidden: tuple[int, ...] = (256, 256)
    steps: int = Field(150_000, ge=1)
    lr: float = Field(6.3e-4, gt=0, le=1)
    gamma: float = Field(0.99, ge=0, le=1)
    n_step: int = Field(3, ge=1, le=100)
    batch_size: int = Field(128, ge=1, le=65_536)
    replay_size: int = Field(100_000, ge=1, le=10_000_000)
    learning_starts: int = Field(1_000, ge=0)
    polyak: float = Field(0.005, gt=0, le=1)
    """target <- (1 - polyak) target + polyak online, after every update"""
    eps_start: float = Field(1.0, ge=0, le=1)
    eps_end: float = Field(0.05, ge=0, le=1)
    eps_fraction: float = Field(0.12, gt=0, le=1)
    """fraction of ``steps`` over which epsilon falls linearly from eps_start to eps_end"""
    grad_clip: float = Field(10.0, gt=0)
    episode_steps: int | None = Field(None, ge=1, le=1_000_000)
    """the teacher's episode time limit (None: the task's); a longer horizon than the evaluated one makes
    a CartPole-v0 teacher keep the cart in bounds well past 200 steps, a margin its student needs"""
    eval_every: int = Field(10_000, ge=1)
    eval_episodes: int = Field(30, ge=1, le=100_000)


class DuelingMLP(nn.Module):
    """ReLU MLP trunk, then Q(s, a) = V(s) + A(s, a) - mean_a A(s, a)."""

    def __init__(self, n_obs: int, n_actions: int, hidden: tuple[int, ...]):
        super().__init__()
        layers: list[nn.Module] = []
        width = n_obs
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.trunk = nn.Sequential(*layers)
        self.value = nn.Linear(width, 1)
        self.advantage = nn.Linear(width, n_actions)
        self.n_obs, self.n_actions, self.hidden = n_obs, n_actions, tuple(hidden)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = self.trunk(obs)
        a = self.advantage(h)
        return self.value(h) + a - a.mean(dim=1, keepdim=True)

    @torch.no_grad()
    def q_numpy(self, obs: np.ndarray) -> np.ndarray:
        """Q-values (B, A) of observations (B, n_obs), float64."""
        return self(torch.as_tensor(np.asarray(obs), dtype=torch.float32)).double().numpy()


class NStepReplay:
    """Ring buffer of n-step transitions (obs, action, discounted n-step return, obs after n, done, gamma^k)."""

    def __init__(self, capacity: int, n_obs: int, n_step: int, gamma: float):
        self.capacity, self.n_step, self.gamma = capacity, n_step, gamma
        self.obs = np.zeros((capacity, n_obs), np.float32)
        self.next_obs = np.zeros((capacity, n_obs), np.float32)
        self.action = np.zeros(capacity, np.int64)
        self.ret = np.zeros(capacity, np.float32)
        self.done = np.zeros(capacity, np.float32)
        self.discount = np.zeros(capacity, np.float32)
        self.size = self.ptr = 0
        self._window: deque = deque()

    def __len__(self) -> int:
        return self.size

    def push(self, obs, action: int, reward: float, next_obs, terminated: bool, episode_over: bool) -> None:
        """Add one env step; emits the n-step transition that starts n steps back (all of them at episode end)."""
        self._window.append((obs, action, reward, next_obs, terminated))
        if len(self._window) == self.n_step:
            self._emit()
        if episode_over:
            while self._window:
                self._emit()

    def _emit(self) -> None:
        obs, action = self._window[0][0], self._window[0][1]
        ret, disc, last = 0.0, 1.0, self._window[0]
        for step in self._window:
            ret += disc * step[2]
            disc *= self.gamma
            last = step
            if step[4]:
                break
        i = self.ptr
        self.obs[i], self.action[i], self.ret[i] = obs, action, ret
        self.next_obs[i], self.done[i], self.discount[i] = last[3], float(last[4]), disc
        self.ptr = (self.ptr + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self._window.popleft()

    def sample(self, batch: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        idx = rng.integers(0, self.size, batch)
        return {name: torch.from_numpy(getattr(self, name)[idx])
                for name in ("obs", "action", "ret", "next_obs", "done", "discount")}


@dataclass
class TeacherResult:
    net: DuelingMLP
    best_eval_mean: float
    best_eval_step: int
    steps: int
    episodes: int
    wall_s: float
    evals: list[dict] = field(default_factory=list)
    updates: int = 0
    """gradient updates of the online network"""


def _td_update(online: DuelingMLP, target: DuelingMLP, opt: torch.optim.Optimizer, batch: dict,
               cfg: TeacherConfig) -> float:
    with torch.no_grad():
        best_next = online(batch["next_obs"]).argmax(1, keepdim=True)  # double DQN: online picks
        v_next = target(batch["next_obs"]).gather(1, best_next).squeeze(1)  # target values
        y = batch["ret"] + batch["discount"] * (1.0 - batch["done"]) * v_next
    q = online(batch["obs"]).gather(1, batch["action"][:, None]).squeeze(1)
    loss = F.smooth_l1_loss(q, y)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    nn.utils.clip_grad_norm_(online.parameters(), cfg.grad_clip)
    opt.step()
    with torch.no_grad():
        for p, pt in zip(online.parameters(), target.parameters()):
            pt.mul_(1.0 - cfg.polyak).add_(p, alpha=cfg.polyak)
    return float(loss.detach())


def greedy_teacher_returns(net: DuelingMLP, env, seeds: list[int]) -> list[float]:
    """One greedy episode of the teacher per reset seed."""
    returns = []
    for s in seeds:
        obs, _ = env.reset(seed=int(s))
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(int(net.q_numpy(obs[None])[0].argmax()))
            total += float(r)
            done = term or trunc
        returns.append(total)
    return returns


def _teacher_env(env_id: str, episode_steps: int | None):
    """The task (:func:`dsqn_sdk.tasks.make_env`), with the teacher's own time limit if one is set."""
    from ..tasks import make_env

    return make_env(env_id) if episode_steps is None else make_env(env_id, max_episode_steps=episode_steps)


def train_teacher(env_id: str, cfg: TeacherConfig, seed: int, *, deadline: Deadline | None = None,
                  stop_reward: float | None = None,
                  on_event: Callable[[str, dict], None] | None = None) -> TeacherResult:
    """Train the float teacher; keeps the weights of its best greedy evaluation.

    ``deadline`` (:class:`~dsqn_sdk.training.budget.Deadline`) ends training early, after an evaluation; so
    does an evaluation whose mean reaches ``stop_reward``.
    """
    env, eval_env = _teacher_env(env_id, cfg.episode_steps), _teacher_env(env_id, cfg.episode_steps)
    n_obs, n_act = int(env.observation_space.shape[0]), int(env.action_space.n)
    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, 3])
    online = DuelingMLP(n_obs, n_act, cfg.hidden)
    target = copy.deepcopy(online)
    opt = torch.optim.Adam(online.parameters(), lr=cfg.lr)
    memory = NStepReplay(cfg.replay_size, n_obs, cfg.n_step, cfg.gamma)
    best, best_state, best_step, evals = -np.inf, copy.deepcopy(online.state_dict()), 0, []
    t0, episode, updates = time.perf_counter(), 0, 0
    obs, _ = env.reset(seed=seed * 1_000_000 + TEACHER_SEED_OFFSET)
    try:
        for step in range(1, cfg.steps + 1):
            eps = max(cfg.eps_end, cfg.eps_start - (cfg.eps_start - cfg.eps_end) * step / (cfg.eps_fraction * cfg.steps))
            action = int(rng.integers(n_act)) if rng.random() < eps else int(online.q_numpy(obs[None])[0].argmax())
            next_obs, r, term, trunc, _ = env.step(action)
            memory.push(obs, action, float(r), next_obs, bool(term), bool(term or trunc))
            if term or trunc:
                episode += 1
                obs, _ = env.reset(seed=seed * 1_000_000 + TEACHER_SEED_OFFSET + episode)
            else:
                obs = next_obs
            if len(memory) >= max(cfg.learning_starts, cfg.batch_size):
                _td_update(online, target, opt, memory.sample(cfg.batch_size, rng), cfg)
                updates += 1
            last = step == cfg.steps or (deadline is not None and deadline.passed())
            if step % cfg.eval_every == 0 or last:
                k = len(evals)
                base = 10**9 + seed * 1_000_000 + TEACHER_EVAL_OFFSET + k * cfg.eval_episodes
                mean = float(np.mean(greedy_teacher_returns(online, eval_env, list(range(base, base + cfg.eval_episodes)))))
                evals.append({"step": step, "mean": mean, "wall_s": round(time.perf_counter() - t0, 2)})
                if mean > best:
                    best, best_step, best_state = mean, step, copy.deepcopy(online.state_dict())
                if on_event:
                    on_event("teacher_eval", evals[-1])
                last = last or (stop_reward is not None and mean >= stop_reward)
            if last:
                break
    finally:
        env.close()
        eval_env.close()
    online.load_state_dict(best_state)
    return TeacherResult(net=online, best_eval_mean=best, best_eval_step=best_step, steps=step, episodes=episode,
                         wall_s=round(time.perf_counter() - t0, 2), evals=evals, updates=updates)


def save_teacher(path, result: TeacherResult, env_id: str, cfg: TeacherConfig) -> None:
    """An atomic ``torch.save`` of the teacher: weights, shape, env and settings (reusable with ``--teacher``)."""
    import io

    from ..atomic_write import write_bytes_atomic

    buffer = io.BytesIO()
    torch.save({"format": "dsqn-teacher", "format_version": 1, "env_id": env_id,
                "n_obs": result.net.n_obs, "n_actions": result.net.n_actions, "hidden": list(result.net.hidden),
                "state_dict": result.net.state_dict(), "config": cfg.model_dump(),
                "best_eval_mean": result.best_eval_mean, "evals": result.evals}, buffer)
    write_bytes_atomic(path, buffer.getvalue())


def load_teacher(path, env_id: str) -> DuelingMLP:
    """A teacher written by :func:`save_teacher`, checked against ``env_id`` (ValueError, one line)."""
    from ..input_files import safe_torch_load

    payload = safe_torch_load(path, "--teacher")
    if not isinstance(payload, dict) or payload.get("format") != "dsqn-teacher":
        raise ValueError(f"--teacher {path}: not a teacher file written by qsnn train --method distill")
    if payload.get("env_id") != env_id:
        raise ValueError(f"--teacher {path} was trained on {payload.get('env_id')}, not {env_id}")
    net = DuelingMLP(int(payload["n_obs"]), int(payload["n_actions"]), tuple(int(h) for h in payload["hidden"]))
    try:
        net.load_state_dict(payload["state_dict"])
    except (RuntimeError, KeyError, TypeError) as exc:
        raise ValueError(f"--teacher {path}: weights do not match the stored shape: "
                         f"{str(exc).splitlines()[0]}") from None
    return net
