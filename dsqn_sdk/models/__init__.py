"""Shipped example models (package data): short name -> .qsnn file."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

SHIPPED = {"cartpole": "cartpole.qsnn", "acrobot": "acrobot.qsnn"}


def shipped_model_path(name: str) -> Path:
    """Path of a shipped model by short name; KeyError lists the known names."""
    if name not in SHIPPED:
        raise KeyError(f"no shipped model '{name}'; shipped: {', '.join(sorted(SHIPPED))}")
    return Path(str(files(__name__).joinpath(SHIPPED[name])))
