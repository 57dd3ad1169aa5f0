"""Closed-loop runner (library): data path, vector envs = single runs, pacing, energy honesty."""

from __future__ import annotations

from collections.abc import Collection

import numpy as np
import pytest
from conftest import random_model

from dsqn_sdk.backend import Backend, Capabilities, InferResult, OpCounts
from dsqn_sdk.decoding import decode_action
from dsqn_sdk.encoding import Encoder
from dsqn_sdk.energy import EnergyEstimate
from dsqn_sdk.runner import EnvMismatch, run_model
from dsqn_sdk.spikes import as_raster, raster_to_spike_lists


class SpyBackend(Backend):
    """A tiny integrate-and-fire backend that remembers every input it was given.

    Its dynamics are deliberately simple (not the spec's); the runner must treat any backend alike.
    ``energy`` selects what it reports: 'modelled', 'none' (empty list) or 'gaps' (value at even calls only).
    """

    name = "spy"

    def __init__(self, energy: str = "modelled"):
        self.energy_mode = energy
        self.inputs: list = []
        self.batch_sizes: list[int] = []
        self.calls = 0

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities(timing_modes=frozenset({"snntorch", "spinnaker2"}),
                            generators=frozenset({"poisson", "regular", "current"}), batch=True)

    def _prepare(self, model) -> None:
        self.layers = [(layer.weight.astype(np.float32), float(layer.threshold.reshape(-1)[0]))
                       for layer in model.layers]

    def _run(self, raster: np.ndarray):
        x = raster
        spikes = [(raster > 0).astype(np.uint8)]
        for w, thr in self.layers[:-1]:
            v = np.zeros(w.shape[0], np.float32)
            out = np.zeros((x.shape[0], w.shape[0]), np.float32)
            for t in range(x.shape[0]):
                v = 0.9 * v + w @ x[t]
                out[t] = v > thr
                v = np.where(out[t] > 0, 0.0, v)
            spikes.append(out.astype(np.uint8))
            x = out
        trace = np.cumsum(x @ self.layers[-1][0].T, axis=0)
        return trace[-1], trace, spikes

    def _energy(self) -> list[EnergyEstimate]:
        self.calls += 1
        if self.energy_mode == "none":
            return []
        if self.energy_mode == "gaps" and self.calls % 2:
            return [EnergyEstimate.unavailable("fake-meter", "meter not ready")]
        return [EnergyEstimate(value=2e-6, kind="modelled", method="fake-meter", source="test constant")]

    def infer(self, spikes, *, record: Collection[str] = ()) -> InferResult:
        self.inputs.append(spikes)
        raster = as_raster(spikes, self.model.input_size, self.model.T_sim)
        out, trace, sp = self._run(raster)
        return InferResult(output=out, action=int(np.argmax(out)),
                           counts=OpCounts(0, 0, [int(s.sum()) for s in sp]), latency_s=1e-4,
                           energy=self._energy(), spikes=sp if record else None,
                           output_trace=trace if record else None)

    def infer_batch(self, rasters, *, record=()):
        self.batch_sizes.append(len(rasters))
        return super().infer_batch(rasters, record=record)


@pytest.fixture(params=["regular", "poisson"])
def model(request):
    return random_model(generator=request.param, seed=4)


def test_each_step_feeds_the_encoders_raster_and_applies_the_decoded_action(model):
    spy = SpyBackend()
    report = run_model(model, spy, episodes=2, seed=11, keep_traces=True)
    enc = Encoder.for_model(model)
    steps = [(ep.index, t, obs, action, out) for ep in report.traces.episodes
             for t, (obs, action, out) in enumerate(zip(ep.observation, ep.action, ep.output))]
    assert len(spy.inputs) == len(steps) == report.summary.total_steps
    for given, (episode, t, obs, action, out) in zip(spy.inputs, steps):
        assert isinstance(given, np.ndarray)   # the raster as encoded: no round trip through spike lists
        np.testing.assert_array_equal(given, enc.raster(obs, 11, episode, t))   # key (seed, episode, step)
        assert raster_to_spike_lists(given) == enc.spike_lists(obs, 11, episode, t)
        assert action == decode_action(out)


def test_episode_i_uses_env_seed_seed_plus_i():
    import gymnasium as gym
    model = random_model(seed=2)
    report = run_model(model, SpyBackend(), episodes=3, seed=40, keep_traces=True)
    for ep in report.traces.episodes:
        first_obs, _ = gym.make("CartPole-v0").reset(seed=40 + ep.index)
        np.testing.assert_array_equal(ep.observation[0], first_obs)
        assert ep.env_seed == 40 + ep.index


def test_num_envs_4_gives_the_rewards_of_four_separate_single_runs(model):
    vec = run_model(model, "emulator", episodes=4, seed=7, num_envs=4)
    separate = [run_model(model, "emulator", episodes=1, seed=7, start_episode=i).episodes[0] for i in range(4)]
    assert [e.reward for e in vec.episodes] == [e.reward for e in separate]
    assert [e.steps for e in vec.episodes] == [e.steps for e in separate]
    assert len({e.reward for e in separate}) > 1   # the episodes really differ


def test_vector_run_reuses_slots_and_matches_a_sequential_run():
    model = random_model(generator="poisson", seed=9)
    seq = run_model(model, "emulator", episodes=7, seed=3, keep_traces=True)
    spy = SpyBackend()
    vec = run_model(model, "emulator", episodes=7, seed=3, num_envs=3, keep_traces=True)
    vec_spy = run_model(model, spy, episodes=7, seed=3, num_envs=3)
    assert [e.index for e in vec.episodes] == list(range(7))
    assert [e.reward for e in vec.episodes] == [e.reward for e in seq.episodes]
    for a, b in zip(seq.traces.episodes, vec.traces.episodes):
        assert a.action == b.action
        np.testing.assert_array_equal(np.stack(a.output_trace), np.stack(b.output_trace))
    assert max(spy.batch_sizes) == 3 and min(spy.batch_sizes) < 3   # tail batches hold only live episodes
    assert sum(spy.batch_sizes) == vec_spy.summary.total_steps


def test_realtime_pacing_leaves_rewards_unchanged_and_reports_deadlines():
    model = random_model(seed=5, T_sim=2, tick_s=1e-4)   # T_ctrl = 0.2 ms keeps the test short
    fast = run_model(model, "emulator", episodes=3, seed=1)
    paced = run_model(model, "emulator", episodes=3, seed=1, realtime=True)
    assert [e.reward for e in paced.episodes] == [e.reward for e in fast.episodes]
    d = paced.summary.deadline
    assert d is not None and fast.summary.deadline is None
    assert d.control_interval_s == pytest.approx(2e-4)
    assert d.steps == paced.summary.total_steps
    assert sum(e.deadline.missed for e in paced.episodes) == d.missed
    assert (d.missed == 0) == (d.max_overrun_s == 0.0)
    spy = SpyBackend()
    vec = run_model(model, spy, episodes=3, seed=1, realtime=True, num_envs=3)
    assert [e.reward for e in vec.episodes] == [e.reward for e in fast.episodes]
    assert vec.summary.deadline.steps == len(spy.batch_sizes) - 1   # paced batch steps, after one warm-up
    assert vec.summary.deadline.steps < vec.summary.total_steps


def test_energy_is_labelled_and_never_zero_for_unknown():
    model = random_model(seed=1)
    none = run_model(model, SpyBackend(energy="none"), episodes=2)
    assert none.summary.energy_per_inference.kind == "unavailable"
    assert none.summary.energy_per_inference.value is None
    assert "reports no energy" in none.summary.energy_per_inference.source
    gaps = run_model(model, SpyBackend(energy="gaps"), episodes=2)
    assert gaps.summary.energy_per_inference.value is None
    assert gaps.episodes[0].energy_per_episode.value is None
    full = run_model(model, SpyBackend(), episodes=2)
    ep = full.episodes[0]
    assert ep.energy_per_inference.value == pytest.approx(2e-6)
    assert ep.energy_per_episode.value == pytest.approx(2e-6 * ep.steps)
    assert full.summary.energy_per_inference.kind == "modelled"


def test_emulator_energy_figures_come_through_with_their_labels():
    report = run_model(random_model(seed=1), "emulator", episodes=1)
    kinds = {e.method: e.kind for e in report.summary.energy_per_inference_all}
    assert "modelled" in kinds.values()
    assert all((e.value is None) == (e.kind == "unavailable") for e in report.summary.energy_per_inference_all)


def test_summary_matches_the_episode_rows():
    report = run_model(random_model(seed=3), "emulator", episodes=4, seed=2)
    rewards = np.array([e.reward for e in report.episodes])
    assert report.summary.mean_reward == pytest.approx(rewards.mean())
    assert report.summary.std_reward == pytest.approx(rewards.std())
    assert report.summary.total_steps == sum(e.steps for e in report.episodes)
    assert all(e.reward == e.steps for e in report.episodes)   # CartPole pays 1 per step


def test_an_env_with_other_sizes_is_refused_before_running():
    spy = SpyBackend()
    with pytest.raises(EnvMismatch, match="6 observation features"):
        run_model(random_model(), spy, episodes=1, env_id="Acrobot-v1")
    assert spy.inputs == []


def test_forcing_an_env_warns():
    report = run_model(random_model(), SpyBackend(), episodes=1, env_id="CartPole-v1")
    assert report.env_id == "CartPole-v1" and report.model.env_id == "CartPole-v0"
    assert any("forcing environment 'CartPole-v1'" in w for w in report.warnings)


@pytest.mark.parametrize("generator", ["poisson", "regular", "current"])
def test_batched_rasters_equal_one_raster_per_key(generator):
    enc = Encoder.for_model(random_model(generator=generator, feature_scale=[0.5, 1.0, 0.2, 2.0]))
    obs = np.random.default_rng(0).normal(size=(5, 4))
    episodes, steps = [0, 3, 3, 9, 1], [0, 0, 7, 2, 150]
    batch = enc.rasters(obs, 12, episodes, steps)
    for b in range(5):
        np.testing.assert_array_equal(batch[b], enc.raster(obs[b], 12, episodes[b], steps[b]))
    assert batch.dtype == np.float32 and batch.shape == (5, 10, 8)


def hand_wired_cartpole(sign: int = 1):
    """8-16-16-2 'current' model: hidden layers relay the inputs (IF, weight 127); the readout pushes
    right when pole angle + angular velocity > 0 (sign=-1 inverts the policy)."""
    from dsqn_sdk.format.build import build_model
    eye = np.zeros((16, 8), np.int8)
    eye[np.arange(8), np.arange(8)] = 127
    relay = np.zeros((16, 16), np.int8)
    relay[np.arange(8), np.arange(8)] = 127
    out = np.zeros((2, 16), np.int8)
    out[1, 4:8] = np.array([40, -40, 40, -40]) * sign
    out[0] = -out[1]
    return build_model([eye, relay, out], [126.5, 126.5], betas=[1.0, 1.0, 1.0], env_id="CartPole-v0",
                       feature_scale=[2.4, 3.0, 0.21, 3.0], T_sim=10, generator="current")


def test_a_known_good_controller_balances_and_its_inverse_falls():
    # end to end: observation channels, the signed split, decoding and the action index all line up
    good = run_model(hand_wired_cartpole(), "emulator", episodes=3, seed=0, num_envs=3)
    bad = run_model(hand_wired_cartpole(sign=-1), "emulator", episodes=3, seed=0)
    assert [e.reward for e in good.episodes] == [200.0, 200.0, 200.0]
    assert bad.summary.max_reward < 30


def test_energy_tally_merges_like_one_tally_and_keeps_the_weakest_kind():
    from dsqn_sdk.runner.report import EnergyTally
    measured = EnergyEstimate(value=1.0, kind="measured", method="m", source="meter")
    modelled = EnergyEstimate(value=3.0, kind="modelled", method="m", source="meter")
    a, b, whole = EnergyTally(), EnergyTally(), EnergyTally()
    for est, part in ((measured, a), (measured, a), (modelled, b)):
        part.add([est])
        whole.add([est])
    a.merge(b)
    assert a.figures("x") == whole.figures("x")
    means, totals = whole.figures("x")
    assert means[0].kind == "modelled" and means[0].value == pytest.approx(5.0 / 3)
    assert totals[0].value == pytest.approx(5.0)
    missing = EnergyTally()
    missing.add([measured])
    missing.add([])
    assert missing.figures("x")[0][0].value is None


@pytest.mark.parametrize("n", [1, 2, 3, 20, 201, 1000])
def test_latency_stats_are_numpys_median_95th_percentile_mean_and_max(n):
    from dsqn_sdk.runner.report import latency_stats
    latencies = np.random.default_rng(n).lognormal(-11, 0.5, size=n)
    stats = latency_stats(list(latencies))
    assert stats.median == pytest.approx(np.median(latencies), rel=1e-12)
    assert stats.p95 == pytest.approx(np.percentile(latencies, 95), rel=1e-12)
    assert stats.mean == pytest.approx(latencies.mean(), rel=1e-12)
    assert stats.max == latencies.max()
    assert latency_stats([]).median == 0.0
