"""Checkpoint inputs: qsnn train checkpoints, plain state_dicts + architecture, safetensors, pickles, the CLI."""

from __future__ import annotations

import json
import os
import pathlib
import warnings

import numpy as np
import pytest
import snntorch as snn
import torch
from click.testing import CliRunner

from dsqn_converters import Architecture, ConversionError, convert_checkpoint, load_float_network
from dsqn_sdk.cli.main import cli
from dsqn_sdk.format import read_qsnn
from dsqn_sdk.torch_dsqn import DSQN, DSQNConfig, save_checkpoint

CARTPOLE_SCALE = [2.4, 3.0, 0.21, 3.0]


def _dsqn(seed=0, **kw) -> DSQN:
    torch.manual_seed(seed)
    cfg = DSQNConfig(env_id="CartPole-v0", layer_sizes=[8, 32, 32, 2], feature_scale=CARTPOLE_SCALE, **kw)
    return DSQN(cfg)


@pytest.fixture
def dsqn_pt(tmp_path):
    path = tmp_path / "model.pt"
    save_checkpoint(str(path), _dsqn(threshold=0.4, beta=0.7))
    return path


def _sequential() -> torch.nn.Sequential:
    torch.manual_seed(1)
    return torch.nn.Sequential(
        torch.nn.Linear(8, 16, bias=False), snn.Leaky(beta=0.9, threshold=0.6, reset_mechanism="zero"),
        torch.nn.Linear(16, 16, bias=False), snn.Leaky(beta=0.9, threshold=0.6, reset_mechanism="zero"),
        torch.nn.Linear(16, 2, bias=False), snn.Leaky(beta=1.0, reset_mechanism="none"))


class PayloadThatTouches:
    """Unpickling this creates a file: proof that a loader ran code from the checkpoint."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.path),))


# ----------------------------------------------------------------------------- library
def test_qsnn_train_checkpoint_converts_with_its_config(dsqn_pt):
    model, report, net = convert_checkpoint(dsqn_pt, lam=1)
    src = torch.load(dsqn_pt, weights_only=True)["state_dict"]
    w0 = src["fcs.0.weight"].double().numpy()
    scale0 = 127 / np.abs(w0).max()
    assert np.array_equal(model.layers[0].weight, np.clip(np.floor(w0 * scale0), -128, 127).astype(np.int8))
    assert float(model.layers[0].threshold) == pytest.approx(0.4 * scale0, rel=1e-6)
    assert float(model.layers[0].beta) == pytest.approx(0.7)
    assert model.metadata.task.env_id == "CartPole-v0"
    assert model.feature_scale.tolist() == pytest.approx(CARTPOLE_SCALE)
    assert [s.name for s in report.layers] == ["fcs.0", "fcs.1", "fcs.2"]
    assert model.metadata.provenance.source_file == "model.pt"
    assert len(model.metadata.provenance.source_sha256) == 64


def test_plain_sequential_state_dict_with_json_architecture(tmp_path):
    seq = _sequential()
    torch.save(seq.state_dict(), tmp_path / "sd.pt")
    (tmp_path / "arch.json").write_text(json.dumps({"env_id": "CartPole-v0", "T_sim": 12,
                                                    "feature_scale": CARTPOLE_SCALE}))
    from dsqn_converters import load_architecture

    net = load_float_network(tmp_path / "sd.pt", arch=load_architecture(tmp_path / "arch.json"))
    assert [layer.name for layer in net.layers] == ["0", "2", "4"]
    assert [layer.reset for layer in net.layers] == ["zero", "zero", "none"]  # from reset_mechanism_val
    assert float(net.layers[0].threshold) == pytest.approx(0.6)
    assert float(net.layers[0].beta) == pytest.approx(0.9)
    assert net.T_sim == 12
    np.testing.assert_array_equal(net.layers[1].weight, seq[2].weight.detach().double().numpy())


def test_fc_named_state_dict_with_toml_and_options(tmp_path):
    sd = {"fc1.weight": torch.randn(16, 8), "fc2.weight": torch.randn(16, 16), "fc10.weight": torch.randn(2, 16)}
    torch.save(sd, tmp_path / "sd.pt")
    (tmp_path / "arch.toml").write_text('env_id = "CartPole-v0"\nlayer_sizes = [8, 16, 16, 2]\nbeta = 0.85\n')
    from dsqn_converters import load_architecture

    arch = load_architecture(tmp_path / "arch.toml").merged(Architecture(threshold=0.3))
    net = load_float_network(tmp_path / "sd.pt", arch=arch)
    assert [layer.name for layer in net.layers] == ["fc1", "fc2", "fc10"]  # natural order, not string order
    assert float(net.layers[1].beta) == pytest.approx(0.85)
    assert float(net.layers[1].threshold) == pytest.approx(0.3)
    assert any("feature_scale not given" in n for n in net.notes)


def test_safetensors_with_sidecar_json(tmp_path):
    from safetensors.torch import save_file

    seq = _sequential()
    save_file({k: v.contiguous() for k, v in seq.state_dict().items()}, str(tmp_path / "m.safetensors"))
    (tmp_path / "m.json").write_text(json.dumps({"config": {"env_id": "CartPole-v0", "feature_scale": CARTPOLE_SCALE,
                                                            "unknown_training_field": 1}}))
    model, report, _ = convert_checkpoint(tmp_path / "m.safetensors")
    assert model.layer_sizes == [8, 16, 16, 2]
    assert model.layers[0].meta.reset == "zero"


def test_architecture_keys_that_are_missing_name_the_layer(tmp_path):
    torch.save(_sequential().state_dict(), tmp_path / "sd.pt")
    arch = Architecture(env_id="CartPole-v0", layers=["0", "2", "5"])
    with pytest.raises(ConversionError, match="no key '5.weight'") as exc:
        load_float_network(tmp_path / "sd.pt", arch=arch)
    assert exc.value.layer == "5"


def test_mismatched_layer_sizes_name_the_layer(tmp_path):
    torch.save(_sequential().state_dict(), tmp_path / "sd.pt")
    arch = Architecture(env_id="CartPole-v0", layer_sizes=[8, 16, 32, 2])
    with pytest.raises(ConversionError, match="16 -> 16 but the architecture says 16 -> 32") as exc:
        load_float_network(tmp_path / "sd.pt", arch=arch)
    assert exc.value.layer == "2"


def test_weights_that_do_not_chain(tmp_path):
    torch.save({"a.weight": torch.randn(16, 8), "b.weight": torch.randn(2, 12)}, tmp_path / "sd.pt")
    with pytest.raises(ConversionError, match="mismatched layer sizes") as exc:
        load_float_network(tmp_path / "sd.pt", arch=Architecture(env_id="CartPole-v0"))
    assert exc.value.layer == "b"


@pytest.mark.parametrize("value,words", [(torch.zeros(0), "got 0 values"), (torch.tensor([0, 1]), "got 2 values"),
                                         (torch.tensor(1.5), "got 1.5"), (torch.tensor(9), "unknown reset_mechanism_val 9")])
def test_a_reset_mechanism_buffer_that_is_not_one_known_integer_names_the_layer(tmp_path, value, words):
    sd = _sequential().state_dict()
    sd["1.reset_mechanism_val"] = value
    torch.save(sd, tmp_path / "sd.pt")
    with pytest.raises(ConversionError, match=words) as exc:
        load_float_network(tmp_path / "sd.pt", arch=Architecture(env_id="CartPole-v0"))
    assert exc.value.layer == "0"


def _linear_module() -> torch.nn.Module:
    # snn.Leaky's default surrogate is a closure that cannot be pickled, so the whole-module
    # pickle here holds plain nn.Linear layers
    return torch.nn.Sequential(torch.nn.Linear(8, 16, bias=False), torch.nn.Linear(16, 2, bias=False))


def test_pickled_module_is_refused_with_advice(tmp_path):
    torch.save(_linear_module(), tmp_path / "module.pt")
    with pytest.raises(ConversionError) as exc:
        load_float_network(tmp_path / "module.pt")
    msg = str(exc.value)
    assert "pickled" in msg and "state_dict()" in msg and "--trust-pickle" in msg


def test_trust_pickle_loads_a_whole_module(tmp_path):
    mod = _linear_module()
    torch.save(mod, tmp_path / "module.pt")
    net = load_float_network(tmp_path / "module.pt", trust_pickle=True, arch=Architecture(env_id="CartPole-v0"))
    assert net.layer_sizes == [8, 16, 2]
    np.testing.assert_array_equal(net.layers[1].weight, mod[1].weight.detach().double().numpy())


def test_pickle_payload_never_runs(tmp_path):
    marker = tmp_path / "payload-ran"
    torch.save({"fc1.weight": torch.randn(4, 8), "evil": PayloadThatTouches(marker)}, tmp_path / "evil.pt")
    out = tmp_path / "evil.qsnn"
    result = CliRunner().invoke(cli, ["convert", str(tmp_path / "evil.pt"), "-o", str(out), "--env", "CartPole-v0"])
    assert result.exit_code == 1
    assert "pickled" in result.output
    assert not marker.exists()
    assert not out.exists()


# ----------------------------------------------------------------------------- CLI
def test_cli_convert_json_report_and_plots(dsqn_pt, tmp_path):
    out = tmp_path / "m.qsnn"
    result = CliRunner().invoke(cli, ["convert", str(dsqn_pt), "-o", str(out), "--lambda", "3", "--json",
                                      "--check-observations", "20", "--plot", str(tmp_path / "plots")])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert doc["settings"]["lambda"] == [3.0, 3.0, 3.0]
    row = doc["layers"][0]
    assert set(row) >= {"name", "max_abs_weight", "scale", "clipped_fraction", "zero_fraction", "threshold_float",
                        "threshold_int"}
    assert row["clipped_fraction"] > 0.05  # lambda 3 per layer clips
    assert any("clipped" in w for w in doc["warnings"])
    assert doc["fidelity"]["status"] == "ok" and doc["fidelity"]["n_observations"] == 20
    pngs = sorted((tmp_path / "plots").glob("*.png"))
    assert len(pngs) == 3 and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert len(sorted((tmp_path / "plots").glob("*.svg"))) == 3   # default formats: png and svg
    assert read_qsnn(out).metadata.quantization.lam == [3.0, 3.0, 3.0]


def test_cli_default_output_name_and_table(dsqn_pt):
    result = CliRunner().invoke(cli, ["convert", str(dsqn_pt), "--check-observations", "0"])
    assert result.exit_code == 0, result.output
    assert dsqn_pt.with_suffix(".qsnn").is_file()
    assert "fcs.0" in result.output and "threshold float -> int" in result.output


@pytest.mark.parametrize("args, words", [
    (["--lambda", "0"], "lambda must be finite and > 0"),
    (["--lambda", "-2"], "lambda must be finite and > 0"),
    (["--layer-sizes", "8,16,2"], "architecture has 2 layers"),
    (["--lambda", "1e40"], "(lambda 1e+40 x 127 / max|w|), does not fit in float32"),   # the integer threshold
    (["--threshold", "1e39"], "use a smaller lambda or threshold"),                         # overflows float32
])
def test_cli_bad_input_exits_1_and_keeps_the_old_file(dsqn_pt, tmp_path, args, words):
    out = tmp_path / "keep.qsnn"
    out.write_bytes(b"old contents")
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # no NumPy warning on the way to the error
        result = CliRunner().invoke(cli, ["convert", str(dsqn_pt), "-o", str(out), *args])
    assert result.exit_code == 1
    assert words in result.output
    assert "Traceback" not in result.output
    assert out.read_bytes() == b"old contents"
    assert not [p for p in os.listdir(tmp_path) if p.endswith((".tmp", ".partial"))]


def test_cli_nan_and_zero_layers_exit_1_naming_the_layer(tmp_path):
    for name, w2 in [("nan", torch.full((2, 16), float("nan"))), ("zero", torch.zeros(2, 16))]:
        torch.save({"fc1.weight": torch.randn(16, 8), "fc2.weight": w2}, tmp_path / f"{name}.pt")
        out = tmp_path / f"{name}.qsnn"
        result = CliRunner().invoke(cli, ["convert", str(tmp_path / f"{name}.pt"), "-o", str(out),
                                          "--env", "CartPole-v0"])
        assert result.exit_code == 1
        assert "layer fc2" in result.output
        assert not out.exists()


def test_paper_acrobot_setting_lambda32_reports_its_clipping(tmp_path):
    torch.manual_seed(3)
    cfg = DSQNConfig(env_id="Acrobot-v1", layer_sizes=[12, 32, 32, 3], T_sim=20, feature_scale=[1, 1, 1, 1, 12.6, 28.3])
    save_checkpoint(str(tmp_path / "acro.pt"), DSQN(cfg))
    runner = CliRunner()
    rows = {}
    for mode in ("per-layer", "global"):
        r = runner.invoke(cli, ["convert", str(tmp_path / "acro.pt"), "-o", str(tmp_path / f"{mode}.qsnn"),
                                "--lambda", "32", "--max", mode, "--json", "--check-observations", "0"])
        assert r.exit_code == 0, r.output
        doc = json.loads(r.output)
        rows[mode] = [layer["clipped_fraction"] for layer in doc["layers"]]
        assert any("readout (Q) layer fcs.2" in w for w in doc["warnings"])
        q = read_qsnn(tmp_path / f"{mode}.qsnn").metadata.quantization
        assert q.lam == [32.0] * 3 and q.clipped_fraction == rows[mode]
    # lambda 32 per layer pushes every weight above |max|/32 out of range: most weights clip
    assert all(f > 0.5 for f in rows["per-layer"])
    # a global max clips no more than the per-layer max in any layer (its scales are never larger)
    assert all(g <= p for g, p in zip(rows["global"], rows["per-layer"]))
