"""Training-time lookahead: sharper Q-value targets from the task's own simulator.

For a state s and each first action a, every action sequence of length ``depth`` starting
with a is simulated from s (a private copy of the gymnasium environment, set to s), and

    Q_d(s, a) = max over sequences [ r_1 + g r_2 + ... + g^(k-1) r_k + g^k max_a' Q(s_k, a') ]

with k = depth, or the step at which the sequence terminates (then no bootstrap). Q is the
teacher's network. This is an exhaustive depth-limited search with learned leaf values (as in
model-based value expansion, Feinberg et al. 2018); it costs A^depth simulator steps per state
and is only used to label training states: the deployed DSQN is purely reactive.

It needs an environment whose full state can be set: gymnasium's classic-control tasks keep it
in ``env.unwrapped.state`` (CartPole, Acrobot, MountainCar, Pendulum).
"""

from __future__ import annotations

import itertools
from typing import Callable

import numpy as np

MAX_LOOKAHEAD_DEPTH = 4


class LookaheadUnsupported(ValueError):
    """The environment's state cannot be set, so a lookahead is impossible."""


def has_settable_state(env) -> bool:
    return getattr(env.unwrapped, "state", None) is not None


class SimulatorLookahead:
    """Depth-limited search through a private copy of ``env_id`` (see the module docstring)."""

    def __init__(self, env_id: str, depth: int, gamma: float):
        from ..tasks import env_factory

        if not 1 <= depth <= MAX_LOOKAHEAD_DEPTH:
            raise ValueError(f"lookahead depth must be 1..{MAX_LOOKAHEAD_DEPTH} (got {depth})")
        self.sim = env_factory(env_id)().unwrapped
        self.sim.reset(seed=0)
        if not has_settable_state(self.sim):
            raise LookaheadUnsupported(f"{env_id} keeps no settable state in env.unwrapped.state; "
                                       "the lookahead works with gymnasium's classic-control tasks")
        self.n_actions = int(self.sim.action_space.n)
        self.depth, self.gamma = depth, float(gamma)
        self.sequences = list(itertools.product(range(self.n_actions), repeat=depth))

    def _set_state(self, state: np.ndarray) -> None:
        self.sim.state = np.array(state, dtype=np.float64)
        if hasattr(self.sim, "steps_beyond_terminated"):  # CartPole: a fresh, non-terminated episode
            self.sim.steps_beyond_terminated = None

    def _expand(self, state: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
        """(discounted rewards, leaf observations, leaf discounts with 0 where the sequence terminated)."""
        returns, leaves, discounts = np.zeros(len(self.sequences)), [], np.zeros(len(self.sequences))
        for i, seq in enumerate(self.sequences):
            self._set_state(state)
            disc, terminated, obs = 1.0, False, None
            for a in seq:
                obs, r, terminated, _, _ = self.sim.step(a)
                returns[i] += disc * float(r)
                disc *= self.gamma
                if terminated:
                    break
            leaves.append(obs)
            discounts[i] = 0.0 if terminated else disc
        return returns, leaves, discounts

    def q_values(self, states: np.ndarray, leaf_value: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """Q_d (n, A) for simulator states (n, state_dim); ``leaf_value(obs (m, n_obs)) -> Q (m, A)``."""
        out = np.empty((len(states), self.n_actions))
        first = np.array([seq[0] for seq in self.sequences])
        for j, state in enumerate(states):
            returns, leaves, discounts = self._expand(state)
            totals = returns + discounts * leaf_value(np.stack(leaves)).max(axis=1)
            for a in range(self.n_actions):
                out[j, a] = totals[first == a].max()
        return out
