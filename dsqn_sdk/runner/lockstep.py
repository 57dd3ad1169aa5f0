"""Many greedy episodes of a model's task stepped together, for searches that compare network variants.

:func:`lockstep_episodes` plays one episode per slot; each control step, the observations of every
unfinished slot are encoded (keys: the run seed, the slot's episode index, the step) and handed to one
``choose`` call, which returns their actions (one backend call for all, or one per variant). So each
slot's return equals that of :func:`~dsqn_sdk.runner.run_model` for its episode, and only unfinished
episodes are stepped.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np

from ..encoding import Encoder
from ..format.model import QSNNModel
from ..tasks import check_env_matches, env_factory

Choose = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(slot indices, their rasters (B, T_sim, n_in)) -> their actions"""


def lockstep_episodes(model: QSNNModel, episode_of: np.ndarray, seed: int, choose: Choose) -> np.ndarray:
    """The return of each slot j: episode ``episode_of[j]`` of ``model``'s task (env seed seed + that),
    its actions from ``choose``; ``model`` gives the task and the encoding."""
    env_id = model.metadata.task.env_id
    make_env = env_factory(env_id)
    encoder = Encoder.for_model(model)
    n = len(episode_of)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"gymnasium\..*")
        envs = [make_env() for _ in range(n)]
    try:
        check_env_matches(envs[0], model, env_id)
        obs = np.stack([env.reset(seed=seed + int(e))[0] for env, e in zip(envs, episode_of)])
        returns = np.zeros(n)
        steps = np.zeros(n, dtype=np.int64)
        live = np.ones(n, dtype=bool)
        while live.any():
            idx = np.flatnonzero(live)
            actions = choose(idx, encoder.rasters(obs[idx], seed, episode_of[idx], steps[idx]))
            for j, action in zip(idx.tolist(), actions.tolist()):
                obs[j], reward, terminated, truncated, _ = envs[j].step(int(action))
                returns[j] += float(reward)
                live[j] = not (terminated or truncated)
            steps += live
        return returns
    finally:
        for env in envs:
            env.close()
