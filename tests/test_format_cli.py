"""`qsnn inspect` and `qsnn check`: output, --json, exit codes (0 valid, 1 invalid, 2 usage)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import random_model

from dsqn_sdk.cli.main import cli
from dsqn_sdk.format import check_file, read_qsnn, write_qsnn

FIXTURES = Path(__file__).parent / "fixtures" / "v1.0"
ACROBOT = FIXTURES / "valid" / "acrobot_per_neuron_bias.qsnn"


def run(*args):
    return CliRunner().invoke(cli, list(args))


HANG = Path(__file__).parent / "fixtures" / "fuzz_found" / "hdf5_vlen_heap_hang.qsnn"


def test_check_valid_file_exits_0():
    result = run("check", str(ACROBOT))  # default: isolated in a child process
    assert result.exit_code == 0 and "OK" in result.output


def test_check_lists_all_problems_with_code_path_hint(tmp_path):
    path = write_qsnn(random_model(), tmp_path / "m.qsnn")
    with h5py.File(path, "a") as f:
        f["timing"].attrs["mode"] = "fast"
        f["network/layers/1"].attrs["reset"] = "sometimes"
        del f["task"].attrs["env_id"]
    result = run("check", "--timeout", "0", str(path))
    assert result.exit_code == 1
    lines = [ln for ln in result.output.splitlines() if "QSNN-E" in ln]
    assert len(lines) == 3
    assert any("QSNN-E013 at /timing@mode" in ln and "hint:" in ln for ln in lines)
    assert any("QSNN-E013 at /network/layers/1@reset" in ln for ln in lines)
    assert any("QSNN-E012 at /task@env_id" in ln for ln in lines)
    assert "INVALID (3 problems)" in result.output


def test_check_json(tmp_path):
    ok = json.loads(run("check", "--json", str(ACROBOT)).output)
    assert ok == {"file": str(ACROBOT), "valid": True, "issues": []}
    bad = FIXTURES / "invalid" / "E017_beta_above_one.qsnn"
    result = run("check", "--json", "--timeout", "0", str(bad))
    data = json.loads(result.output)
    assert result.exit_code == 1 and data["valid"] is False
    assert data["issues"][0]["code"] == "QSNN-E017" and data["issues"][0]["path"] == "/network/layers/0/beta"


def test_usage_errors_exit_2():
    assert run("check").exit_code == 2
    assert run("inspect").exit_code == 2
    assert run("check", "--bogus", str(ACROBOT)).exit_code == 2


@pytest.mark.parametrize("cmd", ["check", "inspect"])
def test_help(cmd):
    result = run(cmd, "--help")
    assert result.exit_code == 0 and "Exit status" in " ".join(result.output.split())


def test_inspect_shows_the_summary():
    out = run("inspect", str(ACROBOT)).output
    model = read_qsnn(ACROBOT)
    q = model.metadata.quantization
    assert "qsnn format 1.0" in out and "Acrobot-v1" in out and "0=torque -1" in out and "2=torque +1" in out
    assert "T_sim=12" in out and "spinnaker2" in out and "poisson" in out
    assert "12 -> 10 -> 10 -> 3" in out and "(10, 12)" in out
    assert f"{q.scale[0]:.4g}" in out
    thr_float = model.layers[0].threshold / q.scale[0]
    assert f"[{thr_float.min():.6g}..{thr_float.max():.6g}]" in out
    assert "threshold_scale on emulator (mean_return)" in out and "chosen 1" in out
    assert "acrobot_dsqn.pt" in out


def test_inspect_json_weight_statistics_are_measured_from_the_file():
    data = json.loads(run("inspect", "--json", str(ACROBOT)).output)
    model = read_qsnn(ACROBOT)
    for i, layer in enumerate(data["layers"]):
        w = model.layers[i].weight
        assert layer["weight_shape"] == list(w.shape)
        assert layer["weights"]["zero_fraction"] == pytest.approx(float(np.mean(w == 0)))
        assert layer["weights"]["at_clip_fraction"] == pytest.approx(float(np.mean((w == -128) | (w == 127))))
        assert layer["threshold_integer"]["per_neuron"] == (model.layers[i].threshold.ndim == 1)
    assert data["layers"][0]["weights"]["at_clip_fraction"] > 0  # lambda = 3 saturates
    assert data["task"]["action_labels"] == ["torque -1", "torque 0", "torque +1"]
    assert data["provenance"]["tuning"][0]["parameter"] == "threshold_scale"


def test_check_and_inspect_take_a_shipped_model_by_name(tmp_path, monkeypatch):
    from dsqn_sdk.models import shipped_model_path
    monkeypatch.chdir(tmp_path)   # no file called 'acrobot-ft' here
    assert run("check", "--timeout", "0", "acrobot-ft").output.strip() == "acrobot-ft: OK (qsnn format valid)"
    by_name = json.loads(run("inspect", "--json", "acrobot-ft").output)
    by_path = json.loads(run("inspect", "--json", str(shipped_model_path("acrobot-ft"))).output)
    assert by_name.pop("file") == "acrobot-ft"
    by_path.pop("file")
    assert by_name == by_path and by_name["task"]["env_id"] == "Acrobot-v1"


def test_a_file_of_a_shipped_name_is_read_before_the_shipped_model(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shutil.copy(ACROBOT, tmp_path / "cartpole")   # a user's own file that happens to be called so
    data = json.loads(run("inspect", "--json", "cartpole").output)
    assert data["layer_sizes"] == [12, 10, 10, 3]


@pytest.mark.parametrize("cmd", ["check", "inspect", "run"])
def test_a_mistyped_model_name_gets_the_shipped_names_as_hint(cmd, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = run(cmd, "cartpol")
    assert result.exit_code == 1 and "Traceback" not in result.output
    line = next(ln for ln in result.output.splitlines() if "QSNN-E001" in ln)
    assert "file does not exist" in line and "name a shipped model: acrobot," in line and "cartpole," in line


def test_a_missing_path_keeps_the_plain_hint(tmp_path):
    result = run("check", "--json", "--timeout", "0", str(tmp_path / "cartpol.qsnn"))
    issue = json.loads(result.output)["issues"][0]
    assert result.exit_code == 1 and issue["code"] == "QSNN-E001" and issue["hint"] == "check the path"


def test_inspect_invalid_file_exits_1_without_traceback():
    result = run("inspect", str(FIXTURES / "invalid" / "E005_external_link.qsnn"))
    assert result.exit_code == 1 and "QSNN-E005 at /calibration" in result.output
    assert "Traceback" not in result.output


def test_inspect_lists_unknown_items():
    out = run("inspect", str(FIXTURES / "valid" / "cartpole_minor_1_7_unknown_items.qsnn")).output
    assert "qsnn format 1.7" in out and "/calibration/gain" in out


def test_installed_qsnn_console_script(tmp_path):
    exe = shutil.which("qsnn") or str(Path(sys.executable).parent / "qsnn")
    assert os.path.exists(exe)
    ok = subprocess.run([exe, "check", str(ACROBOT)], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert ok.returncode == 0, ok.stderr
    bad = subprocess.run([exe, "check", str(FIXTURES / "invalid" / "E016_nan_threshold.qsnn")],
                         capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert bad.returncode == 1 and "QSNN-E016 at /network/layers/0/threshold" in bad.stdout
    assert "Traceback" not in bad.stdout + bad.stderr
    usage = subprocess.run([exe, "check"], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert usage.returncode == 2


def test_isolated_check_reports_the_same_issues_as_in_process():
    bad = FIXTURES / "invalid" / "E021_threshold_wrong_shape.qsnn"
    assert check_file(bad, timeout_s=60) == check_file(bad)
    assert check_file(ACROBOT, timeout_s=60) == []


def test_isolated_check_survives_a_file_that_makes_hdf5_hang():
    """Found by scripts/fuzz_format.py: corrupt variable-length strings make HDF5 2.0.0 loop forever."""
    result = run("check", "--timeout", "3", str(HANG))
    assert result.exit_code == 1 and "QSNN-E031 at /" in result.output
    assert "CPU time" in result.output or "did not finish" in result.output
