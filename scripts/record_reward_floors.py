#!/usr/bin/env python3
"""Measure every shipped model's mean reward and rewrite the floors tests/test_shipped_rewards.py checks.

Run it when a shipped model changes (and commit the JSON with the model):

    python scripts/record_reward_floors.py                  # emulator and torch, 20 episodes
    python scripts/record_reward_floors.py --margin 5 --backends emulator,torch

Each ``.qsnn`` in dsqn_sdk/models/ runs on each backend for ``--episodes`` greedy episodes on env
seeds ``--seed .. --seed + episodes - 1`` (3,000,000,000 onwards by default: none of them is a
training, evaluation or tuning seed of ``qsnn train``/``qsnn tune``), ``--num-envs`` at once. The floor
is the measured mean minus ``--margin``. The run is deterministic (fixed seeds, regular spike coding),
so the same model on the same backend measures the same mean again; the margin lets a change that
flips a few near-tied decisions through and fails a model that really got worse.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "dsqn_sdk" / "models"
FLOORS = ROOT / "tests" / "data" / "reward_floors.json"


def measure(model: Path, backend: str, episodes: int, seed: int, num_envs: int) -> float:
    """Mean reward of ``model`` on ``backend`` over the given env seeds."""
    import torch

    from dsqn_sdk.runner import run_model

    torch.set_num_threads(1)  # as the test runs it (a batch of 20 is fastest on one thread of a busy machine)
    return float(run_model(str(model), backend, episodes=episodes, seed=seed, num_envs=num_envs).summary.mean_reward)


def record(backends: list[str], episodes: int, seed: int, num_envs: int, margin: float) -> dict:
    """The floors document: the settings, then one entry per (model, backend)."""
    today = datetime.date.today().isoformat()
    entries = []
    for model in sorted(MODELS.glob("*.qsnn")):
        digest = hashlib.sha256(model.read_bytes()).hexdigest()
        for backend in backends:
            mean = measure(model, backend, episodes, seed, num_envs)
            entries.append({"model": model.name, "backend": backend, "model_sha256": digest,
                            "measured_mean": round(mean, 4), "floor": round(mean - margin, 4), "recorded": today})
            print(f"{model.name:20s} {backend:10s} mean {mean:8.2f}  floor {mean - margin:8.2f}", file=sys.stderr)
    return {"episodes": episodes, "seed": seed, "env_seeds": f"{seed} .. {seed + episodes - 1}",
            "num_envs": num_envs, "margin": margin, "command": " ".join(["python", *sys.argv]),
            "floors": entries}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backends", default="emulator,torch", help="comma list of backends (default emulator,torch)")
    ap.add_argument("--episodes", type=int, default=20, help="episodes per model and backend (default 20)")
    ap.add_argument("--seed", type=int, default=3_000_000_000, help="first env seed (default 3,000,000,000)")
    ap.add_argument("--num-envs", type=int, default=20, help="environments stepped at once (default 20)")
    ap.add_argument("--margin", type=float, default=5.0, help="floor = measured mean - margin (default 5)")
    ap.add_argument("-o", "--output", type=Path, default=FLOORS, help="the JSON file (default tests/data/...)")
    args = ap.parse_args()
    doc = record(args.backends.split(","), args.episodes, args.seed, args.num_envs, args.margin)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.output.with_name(args.output.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, args.output)
    print(f"wrote {args.output}", file=sys.stderr)


if __name__ == "__main__":
    main()
