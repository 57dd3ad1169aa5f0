"""Gymnasium environments for a model: creation and the size check against the model's task."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from ..format.model import QSNNModel


class EnvMismatch(ValueError):
    """The environment cannot be driven by the model (unknown id, or observation/action sizes differ)."""


def make_env_factory(env_id: str) -> Callable[[], gym.Env]:
    """A zero-argument constructor of ``env_id`` (raises :class:`EnvMismatch` for an unknown id)."""
    try:
        gym.spec(env_id)
    except gym.error.Error as exc:
        raise EnvMismatch(f"unknown gymnasium environment '{env_id}': {exc}") from None

    def make() -> gym.Env:
        return gym.make(env_id)
    return make


def check_env_matches(env: gym.Env, model: QSNNModel, env_id: str) -> None:
    """Raise :class:`EnvMismatch` unless ``env``'s spaces fit the model's input and output sizes."""
    obs_space, act_space = env.observation_space, env.action_space
    n_obs = int(model.feature_scale.shape[0])
    n_actions = model.output_size
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise EnvMismatch(f"environment '{env_id}' has observation space {obs_space}; the model needs a flat Box")
    if obs_space.shape[0] != n_obs:
        raise EnvMismatch(f"environment '{env_id}' has {obs_space.shape[0]} observation features, the model "
                          f"expects {n_obs} (input layer {model.input_size} = 2 x {n_obs})")
    if not isinstance(act_space, gym.spaces.Discrete):
        raise EnvMismatch(f"environment '{env_id}' has action space {act_space}; the model needs Discrete")
    if int(act_space.n) != n_actions:
        raise EnvMismatch(f"environment '{env_id}' has {int(act_space.n)} actions, the model's readout has "
                          f"{n_actions} neurons")
    if int(np.asarray(act_space.start)) != 0:
        raise EnvMismatch(f"environment '{env_id}' numbers its actions from {act_space.start}; the model's "
                          "action i is readout neuron i, from 0")


VECTOR_MODES = ("auto", "native", "sync", "async")
"""How ``run_model`` steps several environments: 'native' is the task's own vectorised implementation
(gymnasium ``make_vec(..., vectorization_mode="vector_entry_point")``), usable when the runner knows how
to start one of its sub-environments at a seeded episode start (see :data:`NATIVE_STARTS`); 'sync' and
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


def _start_cartpole(vector_env, scalar_env: gym.Env, j: int, seed: int) -> np.ndarray:
    """Put sub-env j of gymnasium's CartPoleVectorEnv at the start ``CartPoleEnv.reset(seed)`` gives;
    returns that start's observation. The unwrapped env is reset: ``gym.make``'s wrappers only check
    and count steps, which the vector env does itself, and going through them more than doubles the
    cost of a start."""
    cartpole = scalar_env.unwrapped
    obs, _ = cartpole.reset(seed=seed)
    vector_env.state[:, j] = cartpole.state
    vector_env.steps[j] = 0
    vector_env.prev_done[j] = False   # no autoreset of this sub-env at the next step
    return obs


NATIVE_STARTS: dict[str, Callable] = {
    "gymnasium.envs.classic_control.cartpole:CartPoleVectorEnv": _start_cartpole,
}
"""Vector entry points whose sub-envs the runner can start at a seeded single-env start (verified
step for step equal to the single env), by entry point, with the function that does it."""


class NativeVectorTask(VectorTask):
    """The task's own vectorised implementation; sub-env episodes started through :data:`NATIVE_STARTS`."""

    def __init__(self, env_id: str, make_env: Callable[[], gym.Env], k: int):
        self.envs = gym.make_vec(env_id, num_envs=k, vectorization_mode="vector_entry_point")
        self._start_one = NATIVE_STARTS[gym.spec(env_id).vector_entry_point]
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
    return gym.spec(env_id).vector_entry_point in NATIVE_STARTS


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
