"""qsnn finetune: the evolution strategy on the int8 weights, its seeds, its record, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_helpers import assert_refused
from click.testing import CliRunner

from dsqn_sdk.cli.main import cli
from dsqn_sdk.finetune import (
    FinetuneInputError,
    FinetuneSettings,
    centred_ranks,
    deployed,
    finetune_weights,
    lockstep_returns,
    selection_seed,
    with_weights,
)
from dsqn_sdk.format import read_qsnn
from dsqn_sdk.models import shipped_model_path
from dsqn_sdk.registry import get_backend
from dsqn_sdk.runner import run_model

RECOVERY = FinetuneSettings(layers=(2,), iterations=20, pairs=4, episodes=10, sigma=4.0, lr=2.0, select_every=5,
                            select_episodes=20)
"""settings that bring the damaged CartPole readout below back (a few seconds on the emulator)"""


@pytest.fixture(scope="module")
def cartpole():
    return read_qsnn(shipped_model_path("cartpole"))


@pytest.fixture(scope="module")
def damaged(cartpole):
    """The shipped CartPole network with Gaussian noise (sd 10 weight steps) on its readout weights."""
    w = cartpole.layers[2].weight.astype(np.int64)
    noisy = w + np.rint(np.random.default_rng(0).normal(0, 10, w.shape)).astype(np.int64)
    return with_weights(cartpole, {2: np.clip(noisy, -127, 127).astype(np.int8)})


@pytest.fixture(scope="module")
def recovered(damaged):
    return finetune_weights(damaged, "emulator", RECOVERY)


def test_centred_ranks_and_deployed_weights_by_hand():
    np.testing.assert_array_equal(centred_ranks(np.array([3.0, 1.0, 2.0])), [0.5, -0.5, 0.0])
    np.testing.assert_array_equal(centred_ranks(np.array([5.0, 5.0])), [-0.5, 0.5])  # ties: by position
    w = deployed({0: np.array([126.6, -130.0, 0.4, -0.6, 200.0], np.float32)})[0]
    assert w.dtype == np.int8
    np.testing.assert_array_equal(w, [127, -127, 0, -1, 127])


def test_lockstep_returns_equal_run_model_per_model(cartpole, damaged):
    backends = [get_backend("emulator"), get_backend("emulator")]
    returns = lockstep_returns([cartpole, damaged], backends, episodes=4, seed=12345)
    for model, row in zip((cartpole, damaged), returns):
        report = run_model(model, "emulator", episodes=4, seed=12345)
        assert list(row) == [ep.reward for ep in report.episodes]
    assert returns[1].mean() < returns[0].mean()   # the damaged copy really plays worse


def test_lockstep_returns_use_run_models_encoding_keys_for_poisson_input():
    model = read_qsnn(shipped_model_path("cartpole-poisson"))
    w = model.layers[1].weight.astype(np.int64)
    noisy = with_weights(model, {1: np.clip(w + np.rint(np.random.default_rng(1).normal(0, 12, w.shape)),
                                           -127, 127).astype(np.int8)})
    returns = lockstep_returns([noisy], [get_backend("emulator")], episodes=5, seed=777)
    report = run_model(noisy, "emulator", episodes=5, seed=777)
    assert list(returns[0]) == [ep.reward for ep in report.episodes]
    assert len(set(returns[0])) > 1   # episodes of different lengths: the keys of every step matter


def test_a_damaged_readout_is_brought_back(damaged, recovered):
    start, chosen = recovered.selections[0], recovered.chosen
    assert start.iteration == 0 and start.mean_return < 50
    assert chosen.iteration > 0 and chosen.mean_return >= 150
    # the selection set is the documented seed range: run_model gives the same mean
    sel = run_model(recovered.model, "emulator", episodes=RECOVERY.select_episodes, seed=selection_seed(RECOVERY.seed))
    assert sel.summary.mean_reward == chosen.mean_return
    # and the gain holds on episodes neither the candidates nor the selection saw
    fresh = {"episodes": 30, "seed": 3_500_000_000}
    assert run_model(recovered.model, "emulator", **fresh).summary.mean_reward >= 150
    assert run_model(damaged, "emulator", **fresh).summary.mean_reward < 50


def test_only_the_chosen_layers_move_and_the_run_is_recorded(damaged, recovered):
    tuned = recovered.model
    for k in (0, 1):
        np.testing.assert_array_equal(tuned.layers[k].weight, damaged.layers[k].weight)
        np.testing.assert_array_equal(tuned.layers[k].threshold, damaged.layers[k].threshold)
    assert tuned.layers[2].weight.dtype == np.int8 and np.abs(tuned.layers[2].weight.astype(int)).max() <= 127
    assert not np.array_equal(tuned.layers[2].weight, damaged.layers[2].weight)
    record = tuned.metadata.provenance.tuning[-1]
    assert record.parameter == "weights_es.2" and record.backend == "emulator"
    assert record.values == [0.0, 5.0, 10.0, 15.0, 20.0] and record.chosen == float(recovered.chosen.iteration)
    assert record.results == [s.mean_return for s in recovered.selections]
    assert damaged.metadata.provenance.tuning == []   # the input is untouched


def test_same_seed_same_network(damaged):
    settings = FinetuneSettings(layers=(2,), iterations=2, pairs=2, episodes=3, sigma=4.0, lr=2.0, select_every=2,
                                select_episodes=3)
    a, b = (finetune_weights(damaged, "emulator", settings) for _ in range(2))
    np.testing.assert_array_equal(a.model.layers[2].weight, b.model.layers[2].weight)
    assert a.selections == b.selections


def test_nothing_better_keeps_the_input(cartpole):
    # steps far below half a weight step: round(m) never changes, so no iteration can beat the input
    settings = FinetuneSettings(iterations=2, pairs=2, episodes=2, lr=1e-4, select_every=1, select_episodes=3)
    result = finetune_weights(cartpole, "emulator", settings)
    assert result.chosen.iteration == 0
    for tuned, layer in zip(result.model.layers, cartpole.layers):
        np.testing.assert_array_equal(tuned.weight, layer.weight)


@pytest.mark.parametrize("changes,words", [
    ({"layers": (3,)}, "layer 3 is not a layer of this model"),
    ({"layers": (1, 1)}, "layers given twice"),
    ({"sigma": 0.0}, "sigma must be a finite number > 0"),
    ({"lr": float("nan")}, "lr must be a finite number > 0"),
    ({"episodes": 0}, "episodes must be >= 1"),
])
def test_bad_settings_are_refused_before_running(cartpole, changes, words):
    with pytest.raises(FinetuneInputError, match=words):
        finetune_weights(cartpole, "emulator", FinetuneSettings(**changes))


def test_cli_writes_a_valid_file_with_its_record(tmp_path):
    out = tmp_path / "tuned.qsnn"
    r = CliRunner().invoke(cli, ["finetune", "cartpole", "-o", str(out), "--layers", "2", "--iterations", "2",
                                 "--pairs", "2", "--episodes", "2", "--select-every", "1", "--select-episodes", "2",
                                 "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert [s["iteration"] for s in doc["selections"]] == [0, 1, 2]
    tuned = read_qsnn(out)
    assert tuned.metadata.provenance.tuning[-1].parameter == "weights_es.2"
    assert CliRunner().invoke(cli, ["check", str(out)]).exit_code == 0


@pytest.mark.parametrize("args,code,words", [
    (["--layers", "7"], 2, "layer 7 is not a layer"),
    (["--sigma", "-1"], 2, "sigma must be a finite number > 0"),
    (["--layers", "a"], 2, "--layers"),
    (["--backend", "nope"], 2, "unknown backend"),
])
def test_cli_bad_input_exits_with_one_line_and_writes_nothing(tmp_path, args, code, words):
    out = tmp_path / "tuned.qsnn"
    assert_refused(["finetune", "cartpole", "-o", str(out), "--iterations", "1", *args], code, words, out)


def test_cli_invalid_model_file_exits_1(tmp_path):
    bad = tmp_path / "bad.qsnn"
    bad.write_bytes(b"not hdf5")
    assert_refused(["finetune", str(bad), "-o", str(tmp_path / "out.qsnn")], 1, "QSNN-E", tmp_path / "out.qsnn")
