"""Acceptance on the shipped models: the .qsnn files are what the README's convert command makes, and they keep
the float policy's behaviour (skipped while the trained checkpoints are not in the repository)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dsqn_converters import convert_checkpoint
from dsqn_converters.fidelity import check_fidelity
from dsqn_sdk.format import read_qsnn

MODELS = Path(__file__).resolve().parents[1] / "dsqn_sdk" / "models"
# the settings README "Converting models" records for each shipped file
SHIPPED_SETTINGS = {
    "cartpole": {},  # fine-tuned quantisation-aware: converts with its recorded lambda 1, per-layer, floor
    "acrobot": {"lam": 1, "max_mode": "per-layer", "rounding": "nearest"},
}


def _need(name: str) -> tuple[Path, Path]:
    pt, qsnn = MODELS / f"{name}.pt", MODELS / f"{name}.qsnn"
    if not pt.is_file() or not qsnn.is_file():
        pytest.skip(f"{pt.name} / {qsnn.name} not shipped yet")
    return pt, qsnn


@pytest.mark.parametrize("name", sorted(SHIPPED_SETTINGS))
def test_shipped_qsnn_is_the_conversion_of_the_shipped_checkpoint(name):
    pt, qsnn = _need(name)
    model, _, _ = convert_checkpoint(pt, **SHIPPED_SETTINGS[name])
    shipped = read_qsnn(qsnn)
    for a, b in zip(model.layers, shipped.layers):
        assert np.array_equal(a.weight, b.weight)
        assert np.array_equal(a.threshold, b.threshold)
    assert shipped.metadata.quantization == model.metadata.quantization
    assert shipped.metadata.provenance.source_sha256 == model.metadata.provenance.source_sha256


@pytest.mark.slow
def test_shipped_cartpole_keeps_the_greedy_reward_and_the_actions():
    pt, _ = _need("cartpole")
    model, _, net = convert_checkpoint(pt)  # the plain command: qsnn convert cartpole.pt
    assert model.metadata.quantization.lam == [1.0, 1.0, 1.0]
    assert net.fine_tuned_for == {"lam": 1.0, "max_mode": "per-layer", "rounding": "floor"}
    fid = check_fidelity(net, model, n_observations=300, episodes=5, seed=0)
    assert fid["status"] == "ok"
    assert fid["episodes"]["quantised_mean_reward"] == 200.0
    assert fid["action_agreement"] >= 0.99  # the target
    assert fid["action_agreement_raw"] >= 0.99  # even without treating float32-level ties as ties
    assert fid["potential_error_max"] < 1e-5


@pytest.mark.slow
def test_pretrained_cartpole_is_what_the_finetuning_improved_on():
    # the DQN-trained start point: its plain conversion keeps the reward but not the actions (README)
    pt = MODELS / "cartpole-pretrained.pt"
    if not pt.is_file():
        pytest.skip("cartpole-pretrained.pt not shipped")
    model, _, net = convert_checkpoint(pt, rounding="nearest")
    fid = check_fidelity(net, model, n_observations=300, seed=0)
    assert net.fine_tuned_for is None
    assert 0.5 < fid["action_agreement"] < 0.95
    assert fid["action_agreement_clear"] == 1.0


@pytest.mark.parametrize("name, target", [("acrobot-ft", {}), ("acrobot-ft-s2", {"target": "spinnaker2"})])
def test_the_fine_tuned_acrobot_models_are_the_documented_conversion_with_layer_1_fine_tuned(name, target):
    # qsnn convert acrobot-ft.pt --rounding nearest [--target spinnaker2], then qsnn finetune --layers 1:
    # every array but layer 1's weights is the conversion's, and the fine-tune is recorded
    pt, qsnn = MODELS / "acrobot-ft.pt", MODELS / f"{name}.qsnn"
    model, _, _ = convert_checkpoint(pt, lam=1, max_mode="per-layer", rounding="nearest", **target)
    shipped = read_qsnn(qsnn)
    for k, (a, b) in enumerate(zip(model.layers, shipped.layers)):
        assert np.array_equal(a.threshold, b.threshold) and np.array_equal(a.beta, b.beta)
        assert np.array_equal(a.weight, b.weight) == (k != 1), k
    moved = shipped.layers[1].weight.astype(int) - model.layers[1].weight.astype(int)
    assert 0 < np.abs(moved).max() <= 10
    assert shipped.metadata.timing == model.metadata.timing
    assert shipped.metadata.provenance.source_sha256 == model.metadata.provenance.source_sha256
    (record,) = shipped.metadata.provenance.tuning
    assert record.parameter == "weights_es.1" and record.backend == "emulator"
    assert "sigma 0.3" in record.note and record.chosen > 0


def test_convert_takes_a_shipped_name_and_writes_into_the_working_folder(tmp_path, monkeypatch):
    import hashlib

    from click.testing import CliRunner

    from dsqn_sdk.cli.main import cli
    from dsqn_sdk.models import shipped_checkpoints, shipped_model_path

    shipped = shipped_model_path("cartpole-nir")
    before = hashlib.sha256(shipped.read_bytes()).hexdigest()
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(cli, ["convert", "cartpole-nir", "--check-observations", "0"])
    assert r.exit_code == 0, r.output
    by_name = read_qsnn(tmp_path / "cartpole-nir.qsnn")
    by_path, _, _ = convert_checkpoint(str(shipped_model_path("cartpole-nir").with_suffix(".pt")))
    assert all(np.array_equal(a.weight, b.weight) for a, b in zip(by_name.layers, by_path.layers))
    assert hashlib.sha256(shipped.read_bytes()).hexdigest() == before   # the package's own file is untouched
    assert {"cartpole", "acrobot", "cartpole-poisson", "cartpole-nir", "acrobot-ft"} == set(shipped_checkpoints())


def test_a_file_named_like_a_shipped_checkpoint_is_converted_instead(tmp_path, monkeypatch):
    from dsqn_sdk.models import checkpoint_file, shipped_model_path

    monkeypatch.chdir(tmp_path)
    assert checkpoint_file("acrobot") == shipped_model_path("acrobot").with_suffix(".pt")
    (tmp_path / "acrobot").write_bytes(b"mine")
    assert checkpoint_file("acrobot") == Path("acrobot")
    with pytest.raises(FileNotFoundError, match="nor the name of a shipped checkpoint"):
        checkpoint_file("cartpole-s2")   # a shipped model, but without a checkpoint of its own
    assert checkpoint_file("missing.pt") == Path("missing.pt")   # a path: the converter refuses it


@pytest.mark.parametrize("command", [["convert"], ["sweep", "--lambdas", "1", "-o", "sweep"]])
def test_a_mistyped_checkpoint_name_lists_the_shipped_checkpoints(command, tmp_path, monkeypatch):
    from cli_helpers import assert_refused

    monkeypatch.chdir(tmp_path)
    assert_refused([command[0], "cartpol", *command[1:]], 1,
                   "checkpoint cartpol: no such file, nor the name of a shipped checkpoint (acrobot, acrobot-ft,",
                   tmp_path / "cartpol.qsnn", tmp_path / "sweep")
