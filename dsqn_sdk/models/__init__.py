"""Shipped example models (package data): short name -> .qsnn file."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

SHIPPED = {"cartpole": "cartpole.qsnn", "acrobot": "acrobot.qsnn"}
"""the default examples (snntorch timing), run by ``qsnn run`` without a model"""
SHIPPED_SPINNAKER2 = {"cartpole-s2": "cartpole-s2.qsnn", "acrobot-s2": "acrobot-s2.qsnn"}
"""the same checkpoints converted for SpiNNaker2 (spinnaker2 timing, weights in [-127, 127], thresholds tuned)"""


def is_shipped(name: str) -> bool:
    """True for the short name of any shipped model."""
    return name in SHIPPED or name in SHIPPED_SPINNAKER2


def shipped_model_path(name: str) -> Path:
    """Path of a shipped model by short name; KeyError lists the known names."""
    file = SHIPPED.get(name) or SHIPPED_SPINNAKER2.get(name)
    if file is None:
        raise KeyError(f"no shipped model '{name}'; shipped: {', '.join(sorted({**SHIPPED, **SHIPPED_SPINNAKER2}))}")
    return Path(str(files(__name__).joinpath(file)))
