"""Vectorised closed loop: the task's own vector env, Sync and Async vector envs all give the rewards of single runs."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import random_model

from dsqn_sdk.runner import EnvMismatch, run_model
from dsqn_sdk.runner.environment import GymVectorTask, NativeVectorTask, make_vector_task
from dsqn_sdk.tasks import env_factory


@pytest.mark.slow
@pytest.mark.parametrize("task,num_envs", [("cartpole", 16), ("acrobot", 16)])
def test_64_episodes_vectorised_equal_64_single_runs(task, num_envs):
    single = run_model(task, "emulator", episodes=64, seed=5)
    vector = run_model(task, "emulator", episodes=64, seed=5, num_envs=num_envs)
    assert [e.index for e in vector.episodes] == list(range(64))
    assert [e.reward for e in vector.episodes] == [e.reward for e in single.episodes]
    assert [e.steps for e in vector.episodes] == [e.steps for e in single.episodes]
    assert [e.spikes_per_inference for e in vector.episodes] == [e.spikes_per_inference for e in single.episodes]
    assert single.summary.spikes_per_inference == vector.summary.spikes_per_inference


def test_cartpole_uses_its_native_vector_env_and_acrobot_a_sync_vector_env():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        cart = make_vector_task("CartPole-v0", env_factory("CartPole-v0"), 3)
        acro = make_vector_task("Acrobot-v1", env_factory("Acrobot-v1"), 3)
    try:
        assert isinstance(cart, NativeVectorTask)
        assert isinstance(acro, GymVectorTask)
    finally:
        cart.close()
        acro.close()
    with pytest.raises(EnvMismatch, match="no vectorised implementation"):
        make_vector_task("Acrobot-v1", env_factory("Acrobot-v1"), 3, mode="native")


def test_a_native_sub_env_starts_where_the_single_env_starts():
    import gymnasium as gym
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        task = make_vector_task("CartPole-v0", env_factory("CartPole-v0"), 4)
        single = gym.make("CartPole-v0")
    try:
        before = task.start([10, 11, 12, 13]).copy()
        for j in range(4):
            np.testing.assert_array_equal(before[j], single.reset(seed=10 + j)[0])
        obs, _, _, _ = task.step(np.array([1, 0, 1, 0]))
        stepped = obs.copy()
        after = task.start([None, 99, None, None])
        np.testing.assert_array_equal(after[1], single.reset(seed=99)[0])
        np.testing.assert_array_equal(after[[0, 2, 3]], stepped[[0, 2, 3]])   # the others untouched
    finally:
        task.close()
        single.close()


@pytest.mark.parametrize("mode", ["native", "sync", "async"])
def test_every_vector_mode_gives_the_single_run_rewards(mode):
    model = random_model(generator="poisson", seed=9)
    single = run_model(model, "emulator", episodes=6, seed=2)
    vector = run_model(model, "emulator", episodes=6, seed=2, num_envs=4, vector_mode=mode)
    assert [e.reward for e in vector.episodes] == [e.reward for e in single.episodes]
    assert len({e.reward for e in single.episodes}) > 1


def test_an_unknown_vector_mode_is_refused_before_running():
    with pytest.raises(ValueError, match="unknown vector_mode 'threads'"):
        run_model("cartpole", "emulator", episodes=1, num_envs=2, vector_mode="threads")


def test_vectorised_episodes_share_out_exactly_the_energy_of_their_inferences():
    """The modelled energy is linear in the counted work, so the episodes' energies of a vectorised run
    add up to those of the same episodes run one by one; episodes that ran side by side over the same
    control steps get equal shares (the shipped CartPole model balances every episode for 200 steps)."""
    single = run_model("cartpole", "emulator", episodes=8, seed=11)
    vector = run_model("cartpole", "emulator", episodes=8, seed=11, num_envs=4)
    assert {e.steps for e in vector.episodes} == {200}
    modelled = [i for i, e in enumerate(single.episodes[0].energy_per_episode_all) if e.value is not None]
    assert len(modelled) == 2
    for i in modelled:
        per_episode = [e.energy_per_episode_all[i].value for e in vector.episodes]
        assert sum(per_episode) == pytest.approx(sum(e.energy_per_episode_all[i].value for e in single.episodes),
                                                 rel=1e-9)
        assert per_episode[:4] == [per_episode[0]] * 4 and per_episode[4:] == [per_episode[4]] * 4
