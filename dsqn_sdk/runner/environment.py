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
