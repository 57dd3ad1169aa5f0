"""qsnn tune: the sequential threshold grid search, its record in the file, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_helpers import assert_refused
from click.testing import CliRunner

from dsqn_sdk.cli.main import cli
from dsqn_sdk.format import read_qsnn, write_qsnn
from dsqn_sdk.models import shipped_model_path
from dsqn_sdk.registry import get_backend
from dsqn_sdk.runner import run_model
from dsqn_sdk.tuning import (
    HOLDOUT_SEED_OFFSET,
    TuningInputError,
    holdout_returns,
    tune_thresholds,
    with_threshold_scale,
)


@pytest.fixture(scope="module")
def cartpole():
    return read_qsnn(shipped_model_path("cartpole"))


def test_with_threshold_scale_changes_one_layer_of_a_copy(cartpole):
    before = [layer.threshold.copy() for layer in cartpole.layers]
    scaled = with_threshold_scale(cartpole, 1, 1.5)
    np.testing.assert_allclose(scaled.layers[1].threshold, before[1] * 1.5, rtol=1e-6)
    np.testing.assert_array_equal(scaled.layers[0].threshold, before[0])
    for layer, old in zip(cartpole.layers, before):
        np.testing.assert_array_equal(layer.threshold, old)  # the input is untouched


def test_a_detuned_layer_is_tuned_back(cartpole):
    detuned = with_threshold_scale(cartpole, 0, 3.0)  # layer 0 barely fires: the policy falls apart
    assert run_model(detuned, "emulator", episodes=3).summary.mean_reward < 100
    tuned, records = tune_thresholds(detuned, "emulator", layers=[0], scales=[0.25, 1 / 3, 0.5, 2.0],
                                     episodes=3, seed=0)
    (rec,) = records
    assert rec.parameter == "threshold_scale.0" and rec.backend == "emulator" and rec.metric == "mean_return"
    assert rec.values == sorted([0.25, 1 / 3, 0.5, 1.0, 2.0])  # 1 is always a candidate
    # every result is what run_model gives for that candidate on the same seeds
    for s, mean in zip(rec.values, rec.results):
        assert mean == run_model(with_threshold_scale(detuned, 0, s), "emulator", episodes=3).summary.mean_reward
    tied_best = [v for v, m in zip(rec.values, rec.results) if m == max(rec.results)]
    assert rec.chosen == min(tied_best, key=lambda v: abs(v - 1.0))  # the best, and of equals the least change
    assert max(rec.results) == 200.0 and rec.chosen < 1
    np.testing.assert_allclose(tuned.layers[0].threshold, detuned.layers[0].threshold * rec.chosen, rtol=1e-6)
    np.testing.assert_array_equal(tuned.layers[1].threshold, detuned.layers[1].threshold)
    assert tuned.metadata.provenance.tuning[-1] == rec


def test_ties_keep_the_scale_closest_to_one_and_history_accumulates(cartpole, tmp_path):
    first, _ = tune_thresholds(cartpole, "emulator", layers=[1], scales=[0.9, 1.1], episodes=2)
    assert first.metadata.provenance.tuning[-1].results == [200.0, 200.0, 200.0]
    assert first.metadata.provenance.tuning[-1].chosen == 1.0
    write_qsnn(first, tmp_path / "once.qsnn")
    backend = get_backend("emulator")  # a ready Backend instance works as well as a name
    second, _ = tune_thresholds(read_qsnn(tmp_path / "once.qsnn"), backend, layers=[0], scales=[0.95],
                                episodes=1)
    backend.close()
    write_qsnn(second, tmp_path / "twice.qsnn")
    history = read_qsnn(tmp_path / "twice.qsnn").metadata.provenance.tuning
    assert [r.parameter for r in history] == ["threshold_scale.1", "threshold_scale.0"]


@pytest.mark.parametrize("kwargs,words", [
    ({"layers": [2]}, "non-spiking readout"),
    ({"layers": [7]}, "not a layer"),
    ({"layers": [0, 0]}, "twice"),
    ({"scales": [0.0]}, "finite number > 0"),
    ({"scales": [float("nan")]}, "finite number > 0"),
    ({"episodes": 0}, "episodes"),
])
def test_bad_requests_are_refused_before_running(cartpole, kwargs, words):
    with pytest.raises(TuningInputError, match=words):
        tune_thresholds(cartpole, "emulator", **kwargs)


def test_cli_tunes_records_in_the_output_and_validates_on_held_out_seeds(tmp_path, cartpole):
    out = tmp_path / "tuned.qsnn"
    r = CliRunner().invoke(cli, ["tune", "cartpole", "-o", str(out), "--scales", "0.9,1.1", "--episodes", "2",
                                 "--validate", "2", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output[r.output.index("{"):])
    assert [s["parameter"] for s in doc["sweeps"]] == ["threshold_scale.0", "threshold_scale.1"]
    assert read_qsnn(out).metadata.provenance.tuning[-1].parameter == "threshold_scale.1"
    held_out = run_model(cartpole, "emulator", episodes=2, seed=HOLDOUT_SEED_OFFSET).summary.mean_reward
    assert doc["validation"] == {"episodes": 2, "input_mean_return": held_out,
                                 "tuned_mean_return": holdout_returns([read_qsnn(out)], episodes=2)[0]}


def test_holdout_seeds_are_not_the_sweep_seeds(cartpole):
    detuned = with_threshold_scale(cartpole, 0, 2.0)
    # a model scoring differently on seeds 0.. and 100000.. shows the two sets differ
    assert holdout_returns([detuned], episodes=3) != [run_model(detuned, "emulator", episodes=3).summary.mean_reward]


@pytest.mark.parametrize("args,code,words", [
    (["--layers", "2"], 2, "non-spiking readout"),
    (["--scales", "0,1"], 2, "finite number > 0"),
    (["--scales", "a,b"], 2, "--scales"),
    (["--backend", "nope"], 2, "unknown backend"),
])
def test_cli_bad_input_exits_with_one_line_and_writes_nothing(tmp_path, args, code, words):
    out = tmp_path / "tuned.qsnn"
    assert_refused(["tune", "cartpole", "-o", str(out), "--episodes", "1", *args], code, words, out)


def test_cli_invalid_model_file_exits_1(tmp_path):
    bad = tmp_path / "bad.qsnn"
    bad.write_bytes(b"not hdf5")
    assert_refused(["tune", str(bad), "-o", str(tmp_path / "out.qsnn")], 1, "QSNN-E", tmp_path / "out.qsnn")


@pytest.mark.parametrize("command", [["tune", "--scales", "1"], ["finetune", "--iterations", "1"]])
def test_an_output_in_a_missing_folder_is_refused_and_no_folder_is_made(tmp_path, command):
    folder = tmp_path / "typo"
    assert_refused([command[0], "cartpole", "-o", str(folder / "out.qsnn"), "--episodes", "1", *command[1:]],
                   2, f"output folder {folder} does not exist", folder)
