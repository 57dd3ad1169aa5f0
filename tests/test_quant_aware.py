"""Quantisation-aware fine-tuning: the forward pass sees exactly the integers qsnn convert writes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dsqn_converters import convert_checkpoint, load_float_network, quantize_network
from dsqn_converters.fidelity import tie_aware_actions
from dsqn_converters.float_reference import float_q_values
from dsqn_sdk.cli.main import cli
from dsqn_sdk.registry import get_backend
from dsqn_sdk.torch_dsqn import DSQN, DSQNConfig, deployable_state_dict, load_checkpoint, save_checkpoint
from dsqn_sdk.training.config import TrainConfig
from dsqn_sdk.training.fast_forward import fast_q_values
from dsqn_sdk.training.loop import train
from dsqn_sdk.training.quant_aware import FINE_TUNED_FOR_KEY, FakeQuantizer, QuantAwareSettings

SETTINGS = [QuantAwareSettings(max_mode=m, rounding=r) for m in ("per-layer", "global") for r in ("floor", "nearest")]


def _net(seed=0, sizes=(8, 32, 32, 2), T=6) -> DSQN:
    torch.manual_seed(seed)
    cfg = DSQNConfig(env_id="CartPole-v0", layer_sizes=list(sizes), T_sim=T, threshold=0.5,
                     feature_scale=[2.4, 3.0, 0.21, 3.0])
    net = DSQN(cfg)
    with torch.no_grad():
        for fc in net.fcs:
            fc.weight.normal_(0.0, 2.0 / fc.in_features ** 0.5)
        net.fcs[-1].weight.mul_(0.1)  # layers of very different ranges, so per-layer and global differ
    return net


def _rasters(n=64, T=6, n_in=8, seed=1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, T, n_in, generator=g) < 0.4).float()


def _on_emulator(model, rasters: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(readout divided by its scale, actions) of ``model`` on the emulator."""
    be = get_backend("emulator")
    be.prepare(model)
    try:
        out = be.infer_batch(rasters)
    finally:
        be.close()
    return np.asarray(out.output, dtype=np.float64) / model.metadata.quantization.scale[-1], np.asarray(out.actions)


@pytest.mark.parametrize("settings", SETTINGS, ids=lambda s: f"{s.max_mode}-{s.rounding}")
def test_saved_grid_weights_convert_to_the_integers_the_forward_pass_used(tmp_path, settings):
    net = _net()
    float_before = load_float_network_from(net, tmp_path / "plain.pt")
    expected, _, _ = quantize_network(float_before, lam=1, max_mode=settings.max_mode, rounding=settings.rounding)
    net.weight_transform = FakeQuantizer(settings)
    save_checkpoint(str(tmp_path / "qat.pt"), net, {FINE_TUNED_FOR_KEY: settings.model_dump()})
    model, report, _ = convert_checkpoint(tmp_path / "qat.pt")  # settings come from the checkpoint's record
    assert report.settings["max_mode"] == settings.max_mode and report.settings["rounding"] == settings.rounding
    for got, want in zip(model.layers, expected.layers):
        assert np.array_equal(got.weight, want.weight)
    assert model.metadata.quantization.scale == pytest.approx(expected.metadata.quantization.scale, rel=1e-6)
    assert not report.warnings
    assert any("fine-tuned quantisation-aware" in n for n in report.notes)


def load_float_network_from(net: DSQN, path) -> object:
    save_checkpoint(str(path), net)
    return load_float_network(path)


@pytest.mark.parametrize("settings", SETTINGS[::3], ids=lambda s: f"{s.max_mode}-{s.rounding}")
def test_converted_file_on_the_emulator_equals_the_float_network(tmp_path, settings):
    net = _net(seed=2)
    net.weight_transform = FakeQuantizer(settings)
    save_checkpoint(str(tmp_path / "qat.pt"), net, {FINE_TUNED_FOR_KEY: settings.model_dump()})
    model, _, fnet = convert_checkpoint(tmp_path / "qat.pt")
    rasters = _rasters(n=400, seed=5).numpy()
    q_float = float_q_values(fnet, rasters)
    q_quant, actions = _on_emulator(model, rasters)
    np.testing.assert_allclose(q_quant, q_float, rtol=1e-4, atol=1e-4 * np.abs(q_float).max())
    assert np.array_equal(actions, tie_aware_actions(q_float, 1e-5 * np.abs(q_float).max()))


def test_plain_weights_are_not_what_the_emulator_computes(tmp_path):
    # the counterpart of the test above: without fine-tuning, rounding changes the outputs
    net = _net(seed=2)
    save_checkpoint(str(tmp_path / "plain.pt"), net)
    model, _, fnet = convert_checkpoint(tmp_path / "plain.pt", rounding="nearest")
    rasters = _rasters(n=400, seed=5).numpy()
    q_quant, _ = _on_emulator(model, rasters)
    assert np.max(np.abs(q_quant - float_q_values(fnet, rasters))) > 1e-3


def test_fast_path_and_module_path_both_use_the_grid_weights():
    net = _net(seed=3)
    ras = _rasters(seed=4)
    plain_fast = fast_q_values(net, ras).detach()
    net.weight_transform = FakeQuantizer(QuantAwareSettings(rounding="floor"))
    q_fast = fast_q_values(net, ras)
    q_module = net(ras)
    torch.testing.assert_close(q_fast, q_module, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(q_fast, plain_fast)


def test_gradient_passes_straight_through_to_the_stored_weights():
    net = _net(seed=4)
    net.weight_transform = FakeQuantizer(QuantAwareSettings())
    grid = DSQN(net.cfg)
    grid.load_state_dict(deployable_state_dict(net))  # a plain network holding the grid values
    ras = _rasters(seed=6)
    fast_q_values(net, ras).pow(2).sum().backward()
    fast_q_values(grid, ras).pow(2).sum().backward()
    for a, b in zip(net.fcs, grid.fcs):
        assert a.weight.grad is not None and a.weight.grad.abs().sum() > 0
        torch.testing.assert_close(a.weight.grad, b.weight.grad)


def test_lambda_other_than_one_is_refused():
    with pytest.raises(ValueError, match="lambda = 1"):
        FakeQuantizer(QuantAwareSettings(lam=3.0))


def test_converting_with_other_settings_warns(tmp_path):
    net = _net()
    net.weight_transform = FakeQuantizer(QuantAwareSettings(rounding="floor"))
    save_checkpoint(str(tmp_path / "qat.pt"), net, {FINE_TUNED_FOR_KEY: {"lam": 1.0, "max_mode": "per-layer",
                                                                          "rounding": "floor"}})
    model, report, _ = convert_checkpoint(tmp_path / "qat.pt", max_mode="global")
    assert any("fine-tuned quantisation-aware for lambda 1, max per-layer" in w for w in report.warnings)
    _, report, _ = convert_checkpoint(tmp_path / "qat.pt", lam=3)
    assert any("fine-tuned quantisation-aware" in w for w in report.warnings)
    # grid weights round to the same integers either way, so another rounding is no mismatch
    floor, report_floor, _ = convert_checkpoint(tmp_path / "qat.pt")
    nearest, report_nearest, _ = convert_checkpoint(tmp_path / "qat.pt", rounding="nearest")
    assert not report_floor.warnings and not report_nearest.warnings
    assert all(np.array_equal(a.weight, b.weight) for a, b in zip(floor.layers, nearest.layers))
    assert not all(np.array_equal(a.weight, b.weight) for a, b in zip(floor.layers, model.layers))


def test_a_malformed_record_is_a_conversion_error(tmp_path):
    net = _net()
    save_checkpoint(str(tmp_path / "bad.pt"), net, {FINE_TUNED_FOR_KEY: {"lam": 1.0, "max_mode": "sideways",
                                                                          "rounding": "floor"}})
    r = CliRunner().invoke(cli, ["convert", str(tmp_path / "bad.pt"), "--check-observations", "0"])
    assert r.exit_code == 1, r.output
    assert FINE_TUNED_FOR_KEY in r.output and "Traceback" not in r.output
    assert not (tmp_path / "bad.qsnn").exists()


def _finetune_cfg(init_from, **kw):
    base = dict(env_id="CartPole-v0", init_from=str(init_from), quant_aware=True, quant_rounding="floor",
                max_steps=200, batch_size=32, replay_size=1000, eval_every=2, eval_episodes=2, eps_start=0.05)
    base.update(kw)
    return TrainConfig(**base)


def test_finetuning_run_starts_from_the_checkpoint_and_writes_grid_weights(tmp_path):
    net = _net(sizes=(8, 16, 16, 2), T=4)
    save_checkpoint(str(tmp_path / "start.pt"), net)
    res = train(_finetune_cfg(tmp_path / "start.pt"), tmp_path / "qat.pt", progress=False)
    payload = torch.load(tmp_path / "qat.pt", weights_only=True)
    assert payload[FINE_TUNED_FOR_KEY] == {"lam": 1.0, "max_mode": "per-layer", "rounding": "floor"}
    first = payload["training"]["eval_history"][0]
    assert (first["episode"], first["step"]) == (0, 0)  # the starting point is evaluated
    tuned, _ = load_checkpoint(str(tmp_path / "qat.pt"))
    assert tuned.cfg.layer_sizes == [8, 16, 16, 2] and tuned.cfg.T_sim == 4  # the network came from start.pt
    for fc in tuned.fcs:
        w = fc.weight.detach().double().numpy()
        x = w * 127 / np.abs(w).max()
        np.testing.assert_allclose(x, np.rint(x), atol=1e-4)  # every weight is an integer level
    last = torch.load(res.last, weights_only=True)
    latent = last["resume"]["latent_state_dict"]["fcs.1.weight"]
    assert not torch.allclose(latent, last["state_dict"]["fcs.1.weight"])  # float weights behind the grid kept
    model, report, _ = convert_checkpoint(tmp_path / "qat.pt")
    assert report.settings["rounding"] == "floor" and not report.warnings


def test_finetuning_resume_continues_from_the_latent_weights(tmp_path):
    net = _net(sizes=(8, 16, 16, 2), T=4)
    save_checkpoint(str(tmp_path / "start.pt"), net)
    whole = train(_finetune_cfg(tmp_path / "start.pt", max_steps=None, max_episodes=8), tmp_path / "w.pt",
                  progress=False)
    part = train(_finetune_cfg(tmp_path / "start.pt", max_steps=None, max_episodes=4), tmp_path / "p.pt",
                 progress=False)
    resumed = train(TrainConfig(env_id="CartPole-v0", max_episodes=8), tmp_path / "p.pt", resume=part.last,
                    progress=False)
    assert resumed.summary["steps"] == whole.summary["steps"] > part.summary["steps"]
    assert np.array_equal(resumed.summary["loss_history"], whole.summary["loss_history"], equal_nan=True)


def test_cli_init_from_another_task_exits_2(tmp_path):
    net = _net(sizes=(8, 16, 16, 2), T=4)
    save_checkpoint(str(tmp_path / "start.pt"), net)
    r = CliRunner().invoke(cli, ["train", "--env", "Acrobot-v1", "-o", str(tmp_path / "x.pt"), "--init-from",
                                 str(tmp_path / "start.pt"), "--quant-aware", "--quiet"])
    assert r.exit_code == 2, r.output
    assert "trained on CartPole-v0" in r.output and not (tmp_path / "x.pt").exists()


@pytest.mark.parametrize("extra,flag", [(["--T", "8"], "--T"), (["--layer-sizes", "8,16,16,2"], "--layer-sizes"),
                                        (["--encoding", "poisson"], "--encoding")])
def test_cli_init_from_refuses_architecture_options(tmp_path, extra, flag):
    net = _net(sizes=(8, 16, 16, 2), T=4)
    save_checkpoint(str(tmp_path / "start.pt"), net)
    r = CliRunner().invoke(cli, ["train", "--env", "CartPole-v0", "-o", str(tmp_path / "x.pt"), "--init-from",
                                 str(tmp_path / "start.pt"), "--quant-aware", "--quiet", *extra])
    assert r.exit_code == 2, r.output
    assert "takes the network and encoding from the checkpoint" in r.output and flag in r.output
    assert not (tmp_path / "x.pt").exists()


def test_cli_quant_aware_finetune_then_convert(tmp_path):
    net = _net(sizes=(8, 16, 16, 2), T=4)
    save_checkpoint(str(tmp_path / "start.pt"), net)
    r = CliRunner().invoke(cli, ["train", "--env", "CartPole-v0", "-o", str(tmp_path / "q.pt"), "--init-from",
                                 str(tmp_path / "start.pt"), "--quant-aware", "--max", "global",
                                 "--max-steps", "100", "--batch", "16", "--eval-episodes", "2", "--quiet", "--json"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["convert", str(tmp_path / "q.pt"), "--check-observations", "50", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output[r.output.index("{"):])
    assert doc["settings"]["max_mode"] == "global" and doc["settings"]["rounding"] == "floor"
    assert doc["fidelity"]["action_agreement"] == 1.0
    assert doc["fidelity"]["potential_error_max"] < 1e-5


def test_finetuning_and_resuming_keep_the_checkpoints_whole_config(tmp_path):
    net = _net(sizes=(8, 16, 16, 2), T=4)
    net.cfg = net.cfg.model_copy(update={"timing_mode": "spinnaker2", "tick_s": 2e-3, "action_labels": ["l", "r"]})
    save_checkpoint(str(tmp_path / "start.pt"), net)
    res = train(_finetune_cfg(tmp_path / "start.pt", max_steps=60), tmp_path / "q.pt", progress=False)
    resumed = train(TrainConfig(env_id="CartPole-v0", max_steps=120), tmp_path / "q2.pt", resume=res.last,
                    progress=False)
    for path in (tmp_path / "q.pt", resumed.output):
        cfg = load_checkpoint(str(path))[0].cfg
        assert (cfg.timing_mode, cfg.tick_s, cfg.action_labels) == ("spinnaker2", 2e-3, ["l", "r"])
