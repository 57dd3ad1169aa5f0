"""The control tasks: what the SDK knows about each gymnasium environment, and the one way to make one.

A first-class task is one :class:`Task` in :data:`TASKS`: its action labels (written into converted
files), the feature scales of its observations (the encoding's divisor), the defaults ``qsnn train``
uses for it, and, where gymnasium has a vectorised implementation the runner can seed per episode,
the function that places one sub-environment at a seeded episode start. Any other gymnasium
environment with a flat ``Box`` observation and ``Discrete`` actions runs too, with generic defaults
(:data:`GENERIC_TRAINING`, scales from the observation bounds).

Every environment the SDK drives is made by :func:`make_env` (or :func:`env_factory` for vector
environments) and checked by :func:`check_spaces`; :func:`check_env_matches` checks it against a model.
Errors are :class:`TaskError` (a ``ValueError``), the model mismatch :class:`EnvMismatch`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    import gymnasium as gym

    from .format.model import QSNNModel


class TaskError(ValueError):
    """An environment id that cannot be made, or whose spaces a DSQN cannot drive."""


class EnvMismatch(TaskError):
    """The environment cannot be driven by the model (unknown id, or observation/action sizes differ)."""


@dataclass(frozen=True)
class TrainingDefaults:
    """What ``qsnn train`` uses for a task unless told otherwise (the paper's DQN settings by default)."""

    hidden: tuple[int, ...] = (64, 64)
    T_sim: int = 10
    eps_decay_unit: Literal["step", "episode"] = "step"
    eps_decay: float = 0.999
    max_episodes: int = 1000
    gamma: float = 0.999
    target_update: int = 10
    target_update_unit: Literal["episode", "step"] = "episode"
    train_every: int = 1


VectorStart = Callable[[Any, "gym.Env", int, int], np.ndarray]
"""(vector env, scalar env, sub-env index j, seed) -> the observation of sub-env j after placing it at the
episode start ``scalar_env.reset(seed=seed)`` gives"""


@dataclass(frozen=True)
class Task:
    """One first-class task."""

    env_id: str
    action_labels: tuple[str, ...]
    """the meaning of each action index (``/task@action_labels`` of converted files)"""
    feature_scale: tuple[float, ...]
    """per observation feature: the value that maps to rate 1 before clipping (spec 'Encoding')"""
    training: TrainingDefaults = TrainingDefaults()
    vector_entry_point: str | None = None
    """gymnasium's vector entry point whose sub-environments :attr:`vector_start` can place"""
    vector_start: VectorStart | None = None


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


_CARTPOLE = dict(action_labels=("push_left", "push_right"), feature_scale=(2.4, 3.0, 0.21, 3.0),
                 vector_entry_point="gymnasium.envs.classic_control.cartpole:CartPoleVectorEnv",
                 vector_start=_start_cartpole)

# CartPole: x in +-2.4 (termination), v ~ +-3, theta in +-0.21 rad (termination), omega ~ +-3 (the paper's
# DQN settings). Acrobot: cos/sin in [-1, 1]; the angular velocities are bounded by 4 pi and 9 pi, but even
# swinging they stay mostly below 2 pi and 4 pi (random policy: 99th percentile 3.4 and 5.6-10.5 rad/s), so
# 2 pi / 4 pi give twice the spike resolution. With 500-step episodes the paper's target copy every 10
# episodes (= every 5 000 steps) learned nothing in 15 k steps; Acrobot's training copies the target every
# 250 steps, updates every 4 env steps, decays epsilon per episode and uses gamma 0.99 (training guide).
TASKS: dict[str, Task] = {task.env_id: task for task in (
    Task("CartPole-v0", **_CARTPOLE),
    Task("CartPole-v1", **_CARTPOLE),
    Task("Acrobot-v1", action_labels=("torque_-1", "torque_0", "torque_+1"),
         feature_scale=(1.0, 1.0, 1.0, 1.0, 2 * math.pi, 4 * math.pi),
         training=TrainingDefaults(hidden=(256, 256), T_sim=20, eps_decay_unit="episode", eps_decay=0.97,
                                   gamma=0.99, target_update=250, target_update_unit="step", train_every=4)),
)}
"""the first-class tasks, by gymnasium id"""

GENERIC_TRAINING = TrainingDefaults()
"""the training defaults of any other environment: [2n, 64, 64, A], T_sim 10, the paper's DQN settings"""


def training_defaults(env_id: str) -> TrainingDefaults:
    """The task's training defaults, :data:`GENERIC_TRAINING` for an environment that is not in :data:`TASKS`."""
    task = TASKS.get(env_id)
    return task.training if task is not None else GENERIC_TRAINING


def action_labels(env_id: str) -> list[str] | None:
    """The task's action labels, None for an environment that is not in :data:`TASKS`."""
    task = TASKS.get(env_id)
    return list(task.action_labels) if task is not None else None


def default_feature_scale(env_id: str, obs_space) -> list[float]:
    """The task's scales, else each feature's finite |bound| (max of |low|, |high|), else 1.0."""
    task = TASKS.get(env_id)
    if task is not None:
        return list(task.feature_scale)
    bound = np.maximum(np.abs(obs_space.low), np.abs(obs_space.high)).astype(np.float64)
    return [float(b) if np.isfinite(b) and b > 0 else 1.0 for b in bound]


# ----------------------------------------------------------------------------- making and checking
def env_factory(env_id: str, **make_kwargs: Any) -> Callable[[], gym.Env]:
    """A zero-argument constructor of ``env_id`` (``gymnasium.make(env_id, **make_kwargs)``); an unknown
    id is a :class:`TaskError` here, before anything is made."""
    import gymnasium as gym

    if not isinstance(env_id, str) or not env_id.strip():
        raise TaskError(f"no gymnasium environment id given (got {env_id!r})")
    try:
        gym.spec(env_id)
    except Exception as exc:  # gymnasium raises several Error subclasses here
        raise TaskError(f"unknown gymnasium environment '{env_id}': {exc}") from None

    def make() -> gym.Env:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # CartPole-v0's deprecation notice, once per environment
            return gym.make(env_id, **make_kwargs)
    return make


def make_env(env_id: str, **make_kwargs: Any) -> gym.Env:
    """``gymnasium.make(env_id, **make_kwargs)``, checked by :func:`check_spaces` (:class:`TaskError`)."""
    make = env_factory(env_id, **make_kwargs)
    try:
        env = make()
    except Exception as exc:
        raise TaskError(f"cannot create environment '{env_id}': {exc}") from None
    try:
        check_spaces(env, env_id)
    except TaskError:
        env.close()
        raise
    return env


def check_spaces(env: gym.Env, env_id: str) -> None:
    """:class:`TaskError` unless ``env`` has a flat ``Box`` observation and ``Discrete`` actions from 0."""
    from gymnasium import spaces

    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        raise TaskError(f"environment '{env_id}' has observation space {obs_space}; a DSQN needs a flat Box")
    if not isinstance(act_space, spaces.Discrete):
        raise TaskError(f"environment '{env_id}' has action space {act_space}; a DSQN needs Discrete")
    if int(np.asarray(act_space.start)) != 0:
        raise TaskError(f"environment '{env_id}' numbers its actions from {act_space.start}; a DSQN's "
                        "action i is readout neuron i, from 0")


def check_env_matches(env: gym.Env, model: QSNNModel, env_id: str) -> None:
    """:class:`EnvMismatch` unless ``env``'s spaces fit the model's input and output sizes."""
    try:
        check_spaces(env, env_id)
    except TaskError as exc:
        raise EnvMismatch(str(exc)) from None
    n_obs = int(model.feature_scale.shape[0])
    n_actions = model.output_size
    if env.observation_space.shape[0] != n_obs:
        raise EnvMismatch(f"environment '{env_id}' has {env.observation_space.shape[0]} observation features, "
                          f"the model expects {n_obs} (input layer {model.input_size} = 2 x {n_obs})")
    if int(env.action_space.n) != n_actions:
        raise EnvMismatch(f"environment '{env_id}' has {int(env.action_space.n)} actions, the model's readout "
                          f"has {n_actions} neurons")


def vector_start(env_id: str) -> VectorStart | None:
    """The function that seeds one sub-env of ``env_id``'s own vectorised implementation, or None."""
    import gymnasium as gym

    task = TASKS.get(env_id)
    if task is None or task.vector_start is None:
        return None
    return task.vector_start if gym.spec(env_id).vector_entry_point == task.vector_entry_point else None
