"""Every shipped model still earns its reward: a recorded floor per model and backend, checked on fixed seeds.

The floors, their seeds and how they were measured are in tests/data/reward_floors.json; a shipped
model without a floor fails. After changing a shipped model, rerun scripts/record_reward_floors.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dsqn_sdk.runner import run_model

ROOT = Path(__file__).resolve().parent.parent
MODELS = sorted((ROOT / "dsqn_sdk" / "models").glob("*.qsnn"))
DOC = json.loads((ROOT / "tests" / "data" / "reward_floors.json").read_text(encoding="utf-8"))
BACKENDS = ("emulator", "torch")
FLOORS = {(e["model"], e["backend"]): e for e in DOC["floors"]}
RERECORD = "rerun python scripts/record_reward_floors.py and commit tests/data/reward_floors.json"


def test_every_shipped_model_has_a_floor_on_every_backend():
    assert MODELS, "no shipped .qsnn models found"
    missing = [(m.name, b) for m in MODELS for b in BACKENDS if (m.name, b) not in FLOORS]
    assert not missing, f"shipped models without a reward floor: {missing}; {RERECORD}"
    stale = sorted(set(FLOORS) - {(m.name, b) for m in MODELS for b in BACKENDS})
    assert not stale, f"floors for models that are not shipped: {stale}; {RERECORD}"


def test_the_floor_seeds_are_none_of_the_training_or_tuning_seeds():
    from dsqn_sdk.training.config import EVAL_SEED_BASE, TRAIN_SEED_STRIDE

    first, last = DOC["seed"], DOC["seed"] + DOC["episodes"] - 1
    assert last < 2**32
    # qsnn train: episode e of seed s resets with s * 1e6 + e; evaluation and --final-eval use
    # 1e9 + s * 1e6 + ... and 2e9 + s * 1e6 + ...; the shipped checkpoints were trained with seeds 0 and 1
    used = [(s * TRAIN_SEED_STRIDE + base, s * TRAIN_SEED_STRIDE + base + TRAIN_SEED_STRIDE)
            for s in (0, 1) for base in (0, EVAL_SEED_BASE, 2 * EVAL_SEED_BASE)]
    assert all(last < lo or first >= hi for lo, hi in used)
    assert first > 200_000  # qsnn tune / sweep: seed .., seed + 50000 .., seed + 100000 .. from seed 0
    for e in DOC["floors"]:
        assert e["floor"] <= e["measured_mean"], e


@pytest.fixture
def one_torch_thread():
    """Batch-20 torch inference on a busy 2-core machine runs many times faster on one thread."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("model", MODELS, ids=lambda p: p.name)
def test_shipped_model_reaches_its_reward_floor(model, backend, one_torch_thread):
    entry = FLOORS.get((model.name, backend))
    assert entry is not None, f"{model.name} on {backend} has no reward floor; {RERECORD}"
    report = run_model(str(model), backend, episodes=DOC["episodes"], seed=DOC["seed"], num_envs=DOC["num_envs"])
    mean = report.summary.mean_reward
    assert report.summary.episodes == DOC["episodes"]
    assert mean >= entry["floor"], (f"{model.name} on {backend}: mean reward {mean:.2f} over env seeds "
                                    f"{DOC['env_seeds']} is below its floor {entry['floor']} (measured "
                                    f"{entry['measured_mean']} on {entry['recorded']})")
