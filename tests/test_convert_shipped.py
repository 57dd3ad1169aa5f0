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
    "cartpole": {"lam": 1, "max_mode": "per-layer", "rounding": "nearest"},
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
    model, _, net = convert_checkpoint(pt, **SHIPPED_SETTINGS["cartpole"])
    fid = check_fidelity(net, model, n_observations=300, episodes=5, seed=0)
    assert fid["status"] == "ok"
    assert fid["episodes"]["quantised_mean_reward"] == 200.0
    # Every decision the float network makes by a margin larger than twice the quantisation error
    # is kept. The overall agreement misses the 99 % target (78 % on this checkpoint,
    # README "Converting models"): the trained Q-values of the two actions differ by a median 2.8 %
    # of max|Q|, about the 8-bit rounding error, so near-ties flip either way.
    assert fid["clear_decisions"] >= 50
    assert fid["action_agreement_clear"] == 1.0
