"""qsnn train: encoding parity, DQN bookkeeping, checkpoints, CLI errors, and a short smoke run."""

from __future__ import annotations

import json
import math
import os
import pickle
import stat

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dsqn_sdk.cli.main import cli
from dsqn_sdk.encoding import Encoder
from dsqn_sdk.torch_dsqn import DSQNConfig, load_checkpoint
from dsqn_sdk.training.agent import DQNAgent
from dsqn_sdk.training.batch_encoding import batch_rasters, encoder_for
from dsqn_sdk.training.checkpoints import write_checkpoint
from dsqn_sdk.training.config import TrainConfig, eval_seeds
from dsqn_sdk.training.loop import epsilon, train
from dsqn_sdk.training.replay import ReplayMemory

SCALE = [2.4, 3.0, 0.21, 3.0]


def _obs(n=64, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, 4)) * np.array([1.5, 2.0, 0.2, 2.5])).astype(np.float32)


@pytest.mark.parametrize("generator", ["regular", "current"])
def test_batch_rasters_equal_encoder_raster(generator):
    enc = encoder_for(generator, SCALE, 1.0, 10)
    obs = _obs()
    obs[0] = [2.4, -3.0, 0.21, 0.0]  # exact boundaries: rate 1 and 0
    batch = batch_rasters(enc, obs).numpy()
    ref = np.stack([Encoder(generator, np.asarray(SCALE), 1.0, 10).raster(o) for o in obs])
    assert batch.shape == (64, 10, 8)
    np.testing.assert_array_equal(batch, ref)
    assert batch.sum() > 0


def test_poisson_batch_rasters_have_the_encoder_rates():
    enc = encoder_for("poisson", SCALE, 1.0, 50)
    obs = np.repeat(np.array([[1.2, -0.6, 0.105, 3.0]], dtype=np.float32), 400, axis=0)
    ras = batch_rasters(enc, obs, torch.Generator().manual_seed(0)).numpy()
    assert set(np.unique(ras)) <= {0.0, 1.0}
    rate = ras.mean(axis=(0, 1))
    np.testing.assert_allclose(rate, enc.rates(obs[0]), atol=0.01)
    again = batch_rasters(enc, obs, torch.Generator().manual_seed(0)).numpy()
    np.testing.assert_array_equal(ras, again)


def test_epsilon_schedules():
    step_cfg = TrainConfig(env_id="CartPole-v0", eps_decay=0.999, eps_decay_unit="step")
    assert epsilon(step_cfg, 0, 0) == 0.5
    assert epsilon(step_cfg, 1000, 3) == pytest.approx(0.5 * 0.999 ** 1000)
    assert epsilon(step_cfg, 10_000, 0) == 0.05
    ep_cfg = TrainConfig(env_id="CartPole-v0", eps_decay=0.9, eps_decay_unit="episode")
    assert epsilon(ep_cfg, 5000, 2) == pytest.approx(0.5 * 0.81)


def test_eval_seeds_are_fresh_and_disjoint_from_training():
    cfg = TrainConfig(env_id="CartPole-v0", seed=3)
    r0, r1 = eval_seeds(cfg, 0), eval_seeds(cfg, 1)
    assert len(r0) == 20 and not set(r0) & set(r1)
    assert min(r0) >= 10**9  # training seeds are seed * 1e6 + episode, far below


def test_replay_ring_and_state_roundtrip():
    mem = ReplayMemory(5, 2)
    for i in range(7):
        mem.push([i, -i], i % 2, float(i), [i + 1, -i - 1], i == 6)
    assert len(mem) == 5 and sorted(mem.reward.tolist()) == [2, 3, 4, 5, 6]
    other = ReplayMemory(5, 2)
    other.load_state_dict(mem.state_dict())
    np.testing.assert_array_equal(other.obs, mem.obs)
    assert other.pos == mem.pos == 2
    o, a, r, o2, term = mem.sample(5, np.random.default_rng(0))
    assert sorted(r.tolist()) == [2, 3, 4, 5, 6] and term.sum() == 1


def test_update_bootstraps_unless_terminated():
    """Time-limit truncation is stored as not terminated: the target includes gamma * max Q'."""
    cfg = DSQNConfig(env_id="CartPole-v0", layer_sizes=[8, 16, 2], T_sim=5, feature_scale=SCALE)
    enc = encoder_for("current", SCALE, 1.0, 5)
    agent = DQNAgent(cfg, enc, lr=0.0, gamma=0.5, loss="mse", double_dqn=False, grad_clip=None, fast_path=True,
                     init="gain", init_gain=2.0, torch_generator=torch.Generator().manual_seed(0))
    obs, nxt = _obs(2, 1), _obs(2, 2)
    with torch.no_grad():
        q = agent.q_values(agent.online, batch_rasters(enc, obs))
        q_next = agent.q_values(agent.target, batch_rasters(enc, nxt)).max(1).values
    a = np.array([0, 1])
    r = np.array([1.0, 1.0], dtype=np.float32)
    q_sa = q[torch.arange(2), torch.from_numpy(a)]
    for term, expected_target in ((np.zeros(2, np.float32), 1.0 + 0.5 * q_next),
                                  (np.ones(2, np.float32), torch.ones(2))):
        loss = agent.update(obs, a, r, nxt, term)
        assert loss == pytest.approx(float(((q_sa - expected_target) ** 2).mean()), rel=1e-5)


def _short_cfg(**kw):
    base = dict(env_id="CartPole-v0", layer_sizes=[8, 16, 16, 2], T_sim=4, max_steps=300, batch_size=32,
                replay_size=1000, eval_every=5, eval_episodes=2)
    base.update(kw)
    return TrainConfig(**base)


def test_training_smoke_run_writes_a_loadable_checkpoint(tmp_path):
    out = tmp_path / "m.pt"
    res = train(_short_cfg(), out, progress=False, safetensors=True)
    s = res.summary
    assert s["steps"] == 300 and s["updates"] == 300 - 32 + 1
    losses = [x for x in s["loss_history"] if not math.isnan(x)]
    assert losses and all(math.isfinite(x) for x in losses)
    payload = torch.load(out, weights_only=True)
    assert payload["format"] == "dsqn-checkpoint" and payload["format_version"] == 1
    net, _ = load_checkpoint(str(out))
    assert [fc.weight.shape for fc in net.fcs] == [(16, 8), (16, 16), (2, 16)]
    assert net.cfg.feature_scale == SCALE and net.cfg.generator == "regular" and net.cfg.T_sim == 4
    assert payload["training"]["summary"]["best_eval_mean"] == s["best_eval_mean"]
    last = torch.load(res.last, weights_only=True)
    assert last["resume"]["counters"]["step"] == 300
    from safetensors.torch import load_file
    st = load_file(str(tmp_path / "m.safetensors"))
    torch.testing.assert_close(st["fcs.0.weight"], payload["state_dict"]["fcs.0.weight"])
    meta = json.loads((tmp_path / "m.json").read_text())
    assert meta["config"]["layer_sizes"] == [8, 16, 16, 2]


def test_same_seed_gives_identical_loss_history(tmp_path):
    a = train(_short_cfg(seed=4, generator="poisson"), tmp_path / "a.pt", progress=False).summary
    b = train(_short_cfg(seed=4, generator="poisson"), tmp_path / "b.pt", progress=False).summary
    c = train(_short_cfg(seed=5, generator="poisson"), tmp_path / "c.pt", progress=False).summary
    assert np.array_equal(a["loss_history"], b["loss_history"], equal_nan=True)
    assert not np.array_equal(a["loss_history"], c["loss_history"], equal_nan=True)


def test_resume_continues_the_step_count_and_matches_an_uninterrupted_run(tmp_path):
    full = train(_short_cfg(max_steps=None, max_episodes=10), tmp_path / "full.pt", progress=False).summary
    first = train(_short_cfg(max_steps=None, max_episodes=5), tmp_path / "part.pt", progress=False)
    resumed = train(TrainConfig(env_id="CartPole-v0", max_episodes=10), tmp_path / "part.pt",
                    resume=first.last, progress=False).summary
    assert first.summary["episodes"] == 5 and resumed["episodes"] == 10
    assert resumed["steps"] > first.summary["steps"]
    assert resumed["steps"] == full["steps"]
    assert np.array_equal(resumed["loss_history"], full["loss_history"], equal_nan=True)


def test_interrupt_leaves_the_last_checkpoint_intact(tmp_path):
    out = tmp_path / "m.pt"

    def interrupt(kind, info):
        if info["episode"] >= 10:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(_short_cfg(max_steps=None, max_episodes=50), out, progress=False, on_event=interrupt)
    last = torch.load(tmp_path / "m.last.pt", weights_only=True)
    assert last["resume"]["counters"]["episode"] == 10
    load_checkpoint(str(out))
    assert not [p for p in os.listdir(tmp_path) if p.endswith((".tmp", ".partial"))]


def test_failed_checkpoint_write_keeps_the_old_file(tmp_path):
    out = tmp_path / "m.pt"
    train(_short_cfg(max_steps=100), out, progress=False)
    before = out.read_bytes()
    net, _ = load_checkpoint(str(out))
    with pytest.raises((TypeError, AttributeError, pickle.PicklingError)):
        write_checkpoint(out, net, {"not_storable": lambda: 0})
    assert out.read_bytes() == before
    assert not [p for p in os.listdir(tmp_path) if p.endswith((".tmp", ".partial"))]


# ---- CLI ----

def _invoke(args):
    return CliRunner().invoke(cli, ["train", *args])


def test_cli_trains_and_prints_json(tmp_path):
    out = tmp_path / "c.pt"
    r = _invoke(["--env", "CartPole-v0", "-o", str(out), "--layer-sizes", "8,16,2", "--T", "3", "--max-steps", "150",
                 "--batch", "16", "--eval-episodes", "2", "--json", "--quiet"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output[r.output.index("{"):])
    assert s["steps"] == 150 and out.exists()


@pytest.mark.parametrize("args,needle", [
    (["--env", "NoSuchEnv-v9"], "unknown gymnasium environment"),
    (["--env", "Pendulum-v1"], "action space"),
    (["--env", "FrozenLake-v1"], "observation space"),
    (["--env", "CartPole-v0", "--layer-sizes", "4,64,2"], "first size must be"),
    (["--env", "CartPole-v0", "--layer-sizes", "8,64,3"], "last size must be 2"),
    (["--env", "CartPole-v0", "--feature-scale", "1,2"], "feature scale"),
])
def test_cli_bad_input_exits_2_before_training(tmp_path, args, needle):
    out = tmp_path / "x.pt"
    r = _invoke([*args, "-o", str(out), "--quiet"])
    assert r.exit_code == 2, r.output
    assert needle in r.output and "Traceback" not in r.output
    assert not out.exists()


def test_cli_unwritable_output_exits_2(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        # as root every folder is writable; /sys refuses new files even to root
        target = locked / "m.pt" if not os.access(locked, os.W_OK) else "/sys/m.pt"
        r = _invoke(["--env", "CartPole-v0", "-o", str(target), "--quiet"])
        assert r.exit_code == 2 and "not writable" in r.output
    finally:
        locked.chmod(stat.S_IRWXU)
    r = _invoke(["--env", "CartPole-v0", "-o", str(tmp_path / "missing" / "m.pt"), "--quiet"])
    assert r.exit_code == 2 and "does not exist" in r.output


@pytest.mark.slow
def test_cli_seeds_run_in_parallel_processes(tmp_path):
    out = tmp_path / "m.pt"
    r = _invoke(["--env", "CartPole-v0", "-o", str(out), "--seeds", "0,1", "--layer-sizes", "8,8,2", "--T", "2",
                 "--max-steps", "60", "--batch", "8", "--eval-episodes", "1", "--json"])
    assert r.exit_code == 0, r.output
    summaries = json.loads(r.output[r.output.index("["):])
    assert [s["seed"] for s in summaries] == [0, 1]
    a, b = (torch.load(tmp_path / f"m-s{s}.pt", weights_only=True) for s in (0, 1))
    assert not torch.equal(a["state_dict"]["fcs.0.weight"], b["state_dict"]["fcs.0.weight"])


def test_cli_resume_checks(tmp_path):
    first = train(_short_cfg(max_steps=None, max_episodes=5), tmp_path / "p.pt", progress=False)
    r = _invoke(["--env", "Acrobot-v1", "-o", str(tmp_path / "p.pt"), "--resume", str(first.last), "--quiet"])
    assert r.exit_code == 2 and "was trained on CartPole-v0" in r.output
    r = _invoke(["--env", "CartPole-v0", "-o", str(tmp_path / "p.pt"), "--resume", str(first.last),
                 "--seeds", "0,1", "--quiet"])
    assert r.exit_code == 2 and "cannot be combined" in r.output
    r = _invoke(["--env", "CartPole-v0", "-o", str(tmp_path / "q.pt"), "--resume", str(tmp_path / "p.pt"),
                 "--quiet"])
    assert r.exit_code == 2 and "no training state" in r.output
    r = _invoke(["--env", "CartPole-v0", "-o", str(tmp_path / "p.pt"), "--resume", str(first.last),
                 "--max-episodes", "7", "--json", "--quiet"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output[r.output.index("{"):])
    assert s["episodes"] == 7 and s["steps"] > first.summary["steps"]


def test_presets_paper_defaults_and_overrides():
    from dsqn_sdk.tasks import make_env
    from dsqn_sdk.training.config import resolve_config

    env = make_env("CartPole-v0")
    cfg, net_cfg = resolve_config(TrainConfig(env_id="CartPole-v0"), env)
    assert (cfg.replay_size, cfg.gamma, cfg.lr, cfg.batch_size, cfg.loss) == (10_000, 0.999, 1e-3, 128, "mse")
    assert (cfg.target_update, cfg.target_update_unit, cfg.train_every) == (10, "episode", 1)
    assert (cfg.eps_start, cfg.eps_end, cfg.eps_decay, cfg.eps_decay_unit) == (0.5, 0.05, 0.999, "step")
    assert net_cfg.layer_sizes == [8, 64, 64, 2] and net_cfg.T_sim == 10
    assert (net_cfg.beta, net_cfg.threshold, net_cfg.reset) == (0.8, 0.5, "subtract")
    assert net_cfg.feature_scale == SCALE
    env = make_env("Acrobot-v1")
    cfg, net_cfg = resolve_config(TrainConfig(env_id="Acrobot-v1"), env)
    assert net_cfg.layer_sizes == [12, 256, 256, 3] and net_cfg.T_sim == 20
    assert (cfg.gamma, cfg.target_update, cfg.target_update_unit, cfg.train_every) == (0.99, 250, "step", 4)
    assert cfg.eps_decay_unit == "episode"
    assert net_cfg.feature_scale[4:] == pytest.approx([2 * math.pi, 4 * math.pi])
    cfg, _ = resolve_config(TrainConfig(env_id="Acrobot-v1", gamma=0.999, target_update=10,
                                        target_update_unit="episode"), env)
    assert (cfg.gamma, cfg.target_update, cfg.target_update_unit) == (0.999, 10, "episode")
