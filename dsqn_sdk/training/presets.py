"""Per-task defaults (the paper's where it gives them) and environment checks for ``qsnn train``."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np


class TrainingInputError(ValueError):
    """Bad training input found before any training starts (CLI exit 2)."""


@dataclass(frozen=True)
class TaskPreset:
    hidden: tuple[int, ...]
    T_sim: int
    feature_scale: tuple[float, ...]
    eps_decay_unit: str = "step"
    eps_decay: float = 0.999
    max_episodes: int = 1000
    gamma: float = 0.999
    target_update: int = 10
    target_update_unit: str = "episode"
    train_every: int = 1


# CartPole: x in +-2.4 (termination), v ~ +-3, theta in +-0.21 rad (termination), omega ~ +-3 (the paper's
# DQN settings). Acrobot: cos/sin in [-1, 1]; the angular velocities are bounded by 4 pi and 9 pi, but even
# swinging they stay mostly below 2 pi and 4 pi (random policy: 99th percentile 3.4 and 5.6-10.5 rad/s), so
# 2 pi / 4 pi give twice the spike resolution. With 500-step episodes the paper's target copy every 10
# episodes (= every 5 000 steps) learned nothing in 15 k steps; the Acrobot preset copies every 250 steps,
# updates every 4 env steps, decays epsilon per episode and uses gamma 0.99 (README 'Training').
PRESETS: dict[str, TaskPreset] = {
    "CartPole-v0": TaskPreset(hidden=(64, 64), T_sim=10, feature_scale=(2.4, 3.0, 0.21, 3.0), max_episodes=1000),
    "CartPole-v1": TaskPreset(hidden=(64, 64), T_sim=10, feature_scale=(2.4, 3.0, 0.21, 3.0), max_episodes=1000),
    "Acrobot-v1": TaskPreset(hidden=(256, 256), T_sim=20,
                             feature_scale=(1.0, 1.0, 1.0, 1.0, 2 * math.pi, 4 * math.pi),
                             eps_decay_unit="episode", eps_decay=0.97, max_episodes=1000,
                             gamma=0.99, target_update=250, target_update_unit="step", train_every=4),
}
GENERIC = TaskPreset(hidden=(64, 64), T_sim=10, feature_scale=())


def make_env(env_id: str):
    """gymnasium.make with a clear error; checks Box observations and Discrete actions."""
    import gymnasium as gym
    from gymnasium import spaces

    try:
        gym.spec(env_id)
    except Exception as exc:  # gymnasium raises several Error subclasses here
        raise TrainingInputError(f"unknown gymnasium environment id {env_id!r}: {exc}") from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            env = gym.make(env_id)
        except Exception as exc:
            raise TrainingInputError(f"cannot create environment {env_id!r}: {exc}") from None
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        env.close()
        raise TrainingInputError(f"{env_id}: observation space {obs_space} is not supported "
                                 "(need a 1-D Box)")
    if not isinstance(act_space, spaces.Discrete):
        env.close()
        raise TrainingInputError(f"{env_id}: action space {act_space} is not supported (need Discrete)")
    return env


def preset_for(env_id: str, obs_space) -> TaskPreset:
    """The task's preset; other environments get [2n, 64, 64, A], T=10 and scales from the Box bounds."""
    if env_id in PRESETS:
        return PRESETS[env_id]
    return GENERIC


def default_feature_scale(env_id: str, obs_space) -> list[float]:
    """Preset scales, else each feature's finite |bound| (max of |low|, |high|), else 1.0."""
    preset = PRESETS.get(env_id)
    if preset is not None:
        return list(preset.feature_scale)
    bound = np.maximum(np.abs(obs_space.low), np.abs(obs_space.high)).astype(np.float64)
    return [float(b) if np.isfinite(b) and b > 0 else 1.0 for b in bound]


def check_architecture(layer_sizes: list[int], n_obs: int, n_actions: int, env_id: str) -> None:
    if len(layer_sizes) < 3:
        raise TrainingInputError(f"architecture {layer_sizes} needs at least one hidden layer")
    if any(s <= 0 for s in layer_sizes):
        raise TrainingInputError(f"architecture {layer_sizes} has a non-positive size")
    if layer_sizes[0] != 2 * n_obs:
        raise TrainingInputError(f"architecture {layer_sizes}: first size must be 2 x {n_obs} observation "
                                 f"features = {2 * n_obs} (signed two-neuron split) for {env_id}")
    if layer_sizes[-1] != n_actions:
        raise TrainingInputError(f"architecture {layer_sizes}: last size must be {n_actions} "
                                 f"(actions of {env_id})")
