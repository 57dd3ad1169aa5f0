"""Several environments stepped together for the vectorised closed loop (environments are made and checked
by :mod:`dsqn_sdk.tasks`)."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from ..tasks import EnvMismatch, vector_start

VECTOR_MODES = ("auto", "native", "sync", "async")
"""How ``run_model`` steps several environments: 'native' is the task's own vectorised implementation
(gymnasium ``make_vec(..., vectorization_mode="vector_entry_point")``), usable when the runner knows how
to start one of its sub-environments at a seeded episode start (a task's
:attr:`~dsqn_sdk.tasks.Task.vector_start`); 'sync' and
'async' are gymnasium's ``SyncVectorEnv`` / ``AsyncVectorEnv`` over copies of the single env; 'auto'
takes 'native' when possible, 'sync' otherwise."""


class VectorTask:
    """K environments stepped together, each sub-env started at a seeded episode start on request.

    ``start(seeds)`` starts a new episode in every sub-env j whose seeds[j] is not None, with the same
    initial observation as ``gym.make(env_id).reset(seed=seeds[j])``; the others are left alone.
    """

    def start(self, seeds: list[int | None]) -> np.ndarray:
        """Observations of every sub-env after starting the episodes asked for."""
        raise NotImplementedError

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(observations, rewards, terminated, truncated) of every sub-env; a finished sub-env must be
        started again before its next result means anything."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class GymVectorTask(VectorTask):
    """gymnasium's Sync/AsyncVectorEnv with autoreset *disabled*: gymnasium's autoreset modes reset a
    finished sub-env without a seed, so sub-envs are reset here, explicitly, with their seeds."""

    def __init__(self, make_env: Callable[[], gym.Env], k: int, asynchronous: bool = False):
        vector = gym.vector.AsyncVectorEnv if asynchronous else gym.vector.SyncVectorEnv
        kwargs = {} if asynchronous else {"copy": False}
        self.envs = vector([make_env] * k, autoreset_mode=gym.vector.AutoresetMode.DISABLED, **kwargs)
        self.k = k
        self._started = False
        self._finished = np.zeros(k, dtype=bool)

    def start(self, seeds: list[int | None]) -> np.ndarray:
        if not self._started:
            self._started = True
            obs, _ = self.envs.reset(seed=list(seeds))
            return obs
        # finished sub-envs without a new episode are reset too (unseeded; their results are unused),
        # because a disabled-autoreset vector env must not step a finished sub-env
        mask = self._finished | np.array([s is not None for s in seeds])
        obs, _ = self.envs.reset(seed=list(seeds), options={"reset_mask": mask})
        self._finished[mask] = False
        return obs

    def step(self, actions):
        obs, rewards, terminated, truncated, _ = self.envs.step(actions)
        self._finished |= terminated | truncated
        return obs, rewards, terminated, truncated

    def close(self) -> None:
        self.envs.close()


class NativeVectorTask(VectorTask):
    """The task's own vectorised implementation; sub-env episodes started by the task's ``vector_start``."""

    def __init__(self, env_id: str, make_env: Callable[[], gym.Env], k: int):
        self.envs = gym.make_vec(env_id, num_envs=k, vectorization_mode="vector_entry_point")
        self._start_one = vector_start(env_id)
        self._scalar = make_env()
        # allocates the state; every episode start is then placed explicitly
        self._obs, _ = self.envs.reset(seed=0)

    def start(self, seeds: list[int | None]) -> np.ndarray:
        vector_env = self.envs.unwrapped
        for j, seed in enumerate(seeds):
            if seed is not None:
                self._obs[j] = self._start_one(vector_env, self._scalar, j, seed)
        return self._obs

    def step(self, actions):
        self._obs, rewards, terminated, truncated, _ = self.envs.step(actions)
        return self._obs, rewards, terminated, truncated

    def close(self) -> None:
        self.envs.close()
        self._scalar.close()


def native_vector_available(env_id: str) -> bool:
    """Whether ``env_id`` has a vector entry point whose sub-env episode starts the runner can place."""
    return vector_start(env_id) is not None


def make_vector_task(env_id: str, make_env: Callable[[], gym.Env], k: int, mode: str = "auto") -> VectorTask:
    """K environments of ``env_id`` for the vectorised loop (``mode``: one of :data:`VECTOR_MODES`)."""
    if mode not in VECTOR_MODES:
        raise ValueError(f"unknown vector mode {mode!r}; choose one of {', '.join(VECTOR_MODES)}")
    if mode == "native" and not native_vector_available(env_id):
        raise EnvMismatch(f"environment '{env_id}' has no vectorised implementation the runner can seed per "
                          f"episode (vector entry point: {gym.spec(env_id).vector_entry_point or 'none'})")
    if mode == "native" or (mode == "auto" and native_vector_available(env_id)):
        return NativeVectorTask(env_id, make_env, k)
    return GymVectorTask(make_env, k, asynchronous=mode == "async")
