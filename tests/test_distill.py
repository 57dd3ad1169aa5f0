"""qsnn train --method distill: the n-step replay, the simulator lookahead, the distillation loss and loop, the CLI."""

from __future__ import annotations

import json
import time

import gymnasium as gym
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dsqn_sdk.cli.main import cli
from dsqn_sdk.torch_dsqn import DSQN, DSQNConfig, load_checkpoint
from dsqn_sdk.training.agent import init_weights
from dsqn_sdk.training.batch_encoding import batch_rasters, encoder_for
from dsqn_sdk.training.distill import DistillConfig, distill, distillation_loss
from dsqn_sdk.training.lookahead import SimulatorLookahead
from dsqn_sdk.training.report import TrainReport
from dsqn_sdk.training.teacher import NStepReplay

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _obs(k: int) -> np.ndarray:
    return np.full(2, float(k), dtype=np.float32)


def test_n_step_replay_sums_discounted_rewards_and_bootstraps_from_the_nth_state():
    memory = NStepReplay(capacity=16, n_obs=2, n_step=3, gamma=0.5)
    for k, reward in enumerate([1.0, 2.0, 3.0, 4.0]):
        memory.push(_obs(k), action=k % 2, reward=reward, next_obs=_obs(k + 1), terminated=False, episode_over=False)
    assert len(memory) == 2  # transitions starting at steps 0 and 1 are complete
    assert memory.ret[0] == pytest.approx(1 + 0.5 * 2 + 0.25 * 3)
    assert memory.ret[1] == pytest.approx(2 + 0.5 * 3 + 0.25 * 4)
    assert memory.discount[0] == pytest.approx(0.125)
    assert memory.next_obs[0][0] == 3.0 and memory.next_obs[1][0] == 4.0
    assert memory.done[:2].tolist() == [0.0, 0.0]


def test_n_step_replay_stops_at_termination_and_flushes_the_episode_end():
    memory = NStepReplay(capacity=16, n_obs=2, n_step=3, gamma=0.5)
    memory.push(_obs(0), 0, 1.0, _obs(1), terminated=False, episode_over=False)
    memory.push(_obs(1), 0, 2.0, _obs(2), terminated=True, episode_over=True)
    assert len(memory) == 2
    assert memory.ret[0] == pytest.approx(1 + 0.5 * 2) and memory.done[0] == 1.0
    assert memory.ret[1] == pytest.approx(2.0) and memory.done[1] == 1.0
    assert memory.next_obs[0][0] == 2.0
    # a time-limit end (not terminated) flushes too, but keeps the bootstrap
    memory.push(_obs(5), 1, 1.0, _obs(6), terminated=False, episode_over=True)
    assert len(memory) == 3 and memory.done[2] == 0.0 and memory.discount[2] == pytest.approx(0.5)


def _leaf_value(obs: np.ndarray) -> np.ndarray:
    """A fixed, state-dependent leaf Q for CartPole: distinct per action so the max matters."""
    return np.stack([obs[:, 2] * 10 + obs[:, 0], -obs[:, 2] * 10 + obs[:, 1]], axis=1)


def _reference_step(state, action):
    env = gym.make("CartPole-v0").unwrapped
    env.reset(seed=0)
    env.state = np.array(state, dtype=np.float64)
    obs, r, term, _, _ = env.step(action)
    return obs, r, term, np.array(env.state)


def test_depth_one_lookahead_is_reward_plus_discounted_leaf_value():
    search = SimulatorLookahead("CartPole-v0", depth=1, gamma=0.9)
    state = np.array([0.1, -0.2, 0.03, 0.4])
    q = search.q_values(state[None], _leaf_value)[0]
    for a in range(2):
        obs, r, term, _ = _reference_step(state, a)
        assert not term
        assert q[a] == pytest.approx(r + 0.9 * _leaf_value(obs[None])[0].max())


def test_depth_two_lookahead_backs_up_depth_one_values_and_does_not_bootstrap_past_termination():
    search1 = SimulatorLookahead("CartPole-v0", depth=1, gamma=0.9)
    search2 = SimulatorLookahead("CartPole-v0", depth=2, gamma=0.9)
    state = np.array([0.0, 0.5, 0.05, -0.3])
    q2 = search2.q_values(state[None], _leaf_value)[0]
    for a in range(2):
        _, r, _, next_state = _reference_step(state, a)
        q1_child = search1.q_values(next_state[None], _leaf_value)[0]
        assert q2[a] == pytest.approx(r + 0.9 * q1_child.max())
    # the pole past the angle limit after one push: the value is the reward alone (no leaf term)
    falling = np.array([0.0, 0.0, 0.2, 3.0])
    q = search1.q_values(falling[None], _leaf_value)[0]
    assert q.tolist() == pytest.approx([1.0, 1.0])


def test_lookahead_refuses_a_task_without_settable_state():
    from dsqn_sdk.training.lookahead import LookaheadUnsupported

    with pytest.raises(LookaheadUnsupported, match="settable state"):
        SimulatorLookahead("FrozenLake-v1", depth=1, gamma=0.9)


def test_distillation_loss_is_zero_on_the_target_and_weights_the_advantages():
    target = torch.tensor([[1.0, 3.0], [-2.0, 0.0]])
    assert float(distillation_loss(target.clone(), target, 10.0)) == 0.0
    shifted = target + 0.5  # same advantages, mean off by 0.5
    swapped = target.flip(1)  # same mean, advantages reversed
    assert float(distillation_loss(shifted, target, 10.0)) == pytest.approx(0.125)
    assert float(distillation_loss(swapped, target, 10.0)) > 10 * float(distillation_loss(shifted, target, 10.0))


def test_policy_loss_is_least_at_centred_preferences_of_the_teachers_softmax():
    from dsqn_sdk.training.distill import POLICY_TEMPERATURE, policy_distillation_loss

    target = torch.tensor([[1.0, 1.3, 0.2], [-2.0, -2.5, -1.9]])
    best = (target - target.mean(dim=1, keepdim=True)) / POLICY_TEMPERATURE   # the teacher's softmax, mean 0
    at_best = float(policy_distillation_loss(best, target))
    assert at_best == pytest.approx(0.0, abs=1e-6)
    # the KL part ignores a common offset, the centring term does not: shifted preferences cost a little
    assert float(policy_distillation_loss(best + 5.0, target)) > at_best + 0.01
    # preferences of the right order but too flat or reversed cost more than the exact ones
    assert float(policy_distillation_loss(best * 0.1, target)) > at_best + 0.1
    assert float(policy_distillation_loss(-best, target)) > float(policy_distillation_loss(best * 0.1, target))


def test_policy_distillation_teaches_a_dsqn_a_working_policy():
    cfg = DSQNConfig(env_id="CartPole-v0", layer_sizes=[8, 32, 32, 2], T_sim=10, generator="regular",
                     feature_scale=[2.4, 3.0, 0.21, 3.0])
    student = DSQN(cfg)
    init_weights(student, "gain", 2.0, torch.Generator().manual_seed(0))
    encoder = encoder_for("regular", cfg.feature_scale, 1.0, 10)
    def teacher(obs):   # the controller's Q-values around a level of 50: 'q' would fit that level
        return _linear_cartpole_teacher(obs) + 50.0

    result = distill(teacher, student, encoder, "CartPole-v0",
                     DistillConfig(rounds=3, episodes_per_round=10, epochs=3, select_episodes=10, loss="policy"),
                     seed=1, select_seeds=lambda rnd: list(range(10**9 + 10 * rnd, 10**9 + 10 * rnd + 10)))
    assert result.best_mean >= 150, [r["select_mean"] for r in result.rounds]
    student.load_state_dict(result.best_state)
    with torch.no_grad():
        obs = np.array([[0.0, 0.0, 0.05, 0.0], [0.0, 0.0, -0.05, 0.0]])
        y = student(batch_rasters(encoder, obs, None)).numpy()
    # the readout holds preferences near 0, not the teacher's Q level, in the teacher's order
    assert np.all(np.abs(y.mean(axis=1)) < 10.0), y
    assert list(y.argmax(axis=1)) == list(_linear_cartpole_teacher(obs).argmax(axis=1))


def _linear_cartpole_teacher(obs: np.ndarray) -> np.ndarray:
    """A hand-written CartPole controller as Q-values (it balances 200 steps from every start)."""
    obs = np.atleast_2d(obs)
    z = obs[:, 2] * 10 + obs[:, 3] + obs[:, 1] * 0.1 + obs[:, 0] * 0.05
    return np.stack([-z, z], axis=1)


def test_distill_teaches_a_dsqn_a_working_policy_in_a_few_rounds():
    cfg = DSQNConfig(env_id="CartPole-v0", layer_sizes=[8, 32, 32, 2], T_sim=10, generator="regular",
                     feature_scale=[2.4, 3.0, 0.21, 3.0])
    student = DSQN(cfg)
    init_weights(student, "gain", 2.0, torch.Generator().manual_seed(0))
    untrained = [p.detach().clone() for p in student.parameters()]
    encoder = encoder_for("regular", cfg.feature_scale, 1.0, 10)
    result = distill(_linear_cartpole_teacher, student, encoder, "CartPole-v0",
                     DistillConfig(rounds=3, episodes_per_round=10, epochs=3, select_episodes=10), seed=1,
                     select_seeds=lambda rnd: list(range(10**9 + 10 * rnd, 10**9 + 10 * rnd + 10)))
    means = [r["select_mean"] for r in result.rounds]
    assert result.best_mean == max(means) >= 150, means
    assert means[-1] > means[0]
    assert result.rounds[-1]["states"] > result.rounds[0]["states"]  # DAgger added the student's own states
    assert any(not torch.equal(a, b) for a, b in zip(untrained, result.best_state.values()))
    # 3 epochs of 256-state batches over every state collected so far, per round
    assert result.updates == sum(3 * -(-r["states"] // 256) for r in result.rounds)


def test_a_distill_deadline_counts_wall_time_and_cpu_time_separately():
    from types import SimpleNamespace

    from dsqn_sdk.training.budget import Deadline

    cpu_only = Deadline.share_of(SimpleNamespace(time_limit_s=None, cpu_limit_s=10.0), 100.0, 5.0, 0.5)
    assert cpu_only == Deadline(wall=None, cpu=10.0)
    both = Deadline.share_of(SimpleNamespace(time_limit_s=20.0, cpu_limit_s=10.0), 100.0, 5.0, 1.0)
    assert both == Deadline(wall=120.0, cpu=15.0)
    assert Deadline.share_of(SimpleNamespace(time_limit_s=None, cpu_limit_s=None), 0.0, 0.0, 1.0) is None
    # a sleeping process spends wall time but no CPU time: only the wall deadline passes
    assert not Deadline(cpu=time.process_time() + 5.0).passed()
    assert Deadline(wall=time.perf_counter() - 1e-3).passed()
    assert Deadline(cpu=time.process_time() - 1e-3).passed()
    assert not Deadline().passed()


def test_cli_distill_run_writes_a_convertible_checkpoint_and_reuses_its_teacher(tmp_path):
    out = tmp_path / "cp.pt"
    args = ["train", "--env", "CartPole-v0", "-o", str(out), "--method", "distill", "--teacher-steps", "600",
            "--distill-rounds", "1", "--eval-episodes", "2", "--layer-sizes", "8,16,16,2", "--json", "--quiet"]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    report = TrainReport.model_validate(json.loads(res.stdout))
    teacher = tmp_path / "cp.teacher.pt"
    assert report.distill["teacher"]["file"] == str(teacher) and teacher.exists()
    assert report.last_checkpoint is None and not (tmp_path / "cp.last.pt").exists()
    # the run's updates: the teacher's TD updates (none in 600 steps: they start after 1,000) and the student's
    assert report.distill["teacher"]["updates"] == 0 and report.distill["updates"] > 0
    assert report.updates == report.distill["updates"]
    net, extra = load_checkpoint(str(out))
    assert net.cfg.layer_sizes == [8, 16, 16, 2]
    assert extra["training"]["train_config"]["method"] == "distill"
    before = teacher.read_bytes()
    res = CliRunner().invoke(cli, args[:3] + ["-o", str(tmp_path / "cp2.pt"), "--teacher", str(teacher)] + args[5:])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["distill"]["teacher"]["reused"] is True
    assert teacher.read_bytes() == before and not (tmp_path / "cp2.teacher.pt").exists()
    conv = CliRunner().invoke(cli, ["convert", str(out), "-o", str(tmp_path / "cp.qsnn"), "--check-observations", "0"])
    assert conv.exit_code == 0, conv.output


@pytest.mark.parametrize("extra, message", [
    (["--lookahead", "2"], "only apply to method 'distill'"),
    (["--distill-loss", "policy"], "only apply to method 'distill'"),
    (["--distill-epochs", "8"], "only apply to method 'distill'"),
    (["--method", "distill", "--quant-aware"], "cannot be combined"),
    (["--method", "distill", "--lookahead", "9"], "lookahead"),
])
def test_cli_refuses_inconsistent_distill_options(tmp_path, extra, message):
    res = CliRunner().invoke(cli, ["train", "--env", "CartPole-v0", "-o", str(tmp_path / "m.pt"), *extra])
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output
    assert not (tmp_path / "m.pt").exists()


def test_cli_refuses_a_teacher_of_another_task(tmp_path):
    from dsqn_sdk.training.teacher import DuelingMLP, TeacherConfig, TeacherResult, save_teacher

    path = tmp_path / "ac.teacher.pt"
    save_teacher(path, TeacherResult(net=DuelingMLP(6, 3, (8,)), best_eval_mean=-500.0, best_eval_step=1, steps=1,
                                     episodes=0, wall_s=0.0), "Acrobot-v1", TeacherConfig())
    res = CliRunner().invoke(cli, ["train", "--env", "CartPole-v0", "-o", str(tmp_path / "m.pt"), "--method",
                                   "distill", "--teacher", str(path)])
    assert res.exit_code == 2, res.output
    assert "was trained on Acrobot-v1, not CartPole-v0" in res.output
    assert not (tmp_path / "m.pt").exists()


def test_teacher_runs_its_own_episode_time_limit_and_keeps_its_best_evaluation():
    from dsqn_sdk.training.teacher import TeacherConfig, train_teacher

    events = []
    cfg = TeacherConfig(hidden=(8,), steps=60, episode_steps=5, learning_starts=10, batch_size=8, eval_every=30,
                        eval_episodes=2)
    result = train_teacher("CartPole-v0", cfg, seed=3, on_event=lambda kind, data: events.append((kind, data)))
    assert result.steps == 60 and result.episodes == 12  # CartPole never falls within 5 steps
    assert [d["step"] for _, d in events] == [30, 60]
    assert all(d["mean"] <= 5 for _, d in events)  # evaluation episodes end at the teacher's limit too
    assert result.best_eval_mean == max(d["mean"] for _, d in events)
    # one TD update per step once the replay holds learning_starts transitions (n-step returns lag by < n)
    assert 60 - 10 - cfg.n_step <= result.updates <= 60 - 10 + 1


def test_cli_text_report_of_a_distill_run_names_its_rounds(tmp_path, monkeypatch):
    # a threshold every student reaches, so that the report has a first round at or above it
    monkeypatch.setattr(gym.spec("CartPole-v0"), "reward_threshold", 1.0)
    out = tmp_path / "cp.pt"
    res = CliRunner().invoke(cli, ["train", "--env", "CartPole-v0", "-o", str(out), "--method", "distill",
                                   "--teacher-steps", "600", "--distill-rounds", "2", "--eval-episodes", "2",
                                   "--layer-sizes", "8,16,16,2", "--quiet"])
    assert res.exit_code == 0, res.output
    line = res.stdout.strip().splitlines()[-1]
    assert "Traceback" not in res.output
    assert "best greedy mean" in line and "at distillation round " in line and "at episode -1" not in line
    assert "first >= threshold at round 0 (" in line and line.endswith(f"-> {out}")
