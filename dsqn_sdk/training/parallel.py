"""Several seeds of one training run in parallel processes, one torch thread each."""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from ..format.isolation import safe_worker_path


def seed_output(output: str | Path, seed: int) -> Path:
    """``model.pt`` -> ``model-s<seed>.pt``."""
    output = Path(output)
    return output.with_name(f"{output.stem}-s{seed}{output.suffix or '.pt'}")


def _run_one(cfg_dict: dict, output: str, safetensors: bool) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    from .config import TrainConfig
    from .loop import train

    result = train(TrainConfig.model_validate(cfg_dict), output, safetensors=safetensors, progress=False)
    return result.summary


def train_seeds(cfg, seeds: list[int], output: str | Path, *, safetensors: bool = False,
                jobs: int | None = None) -> list[dict[str, Any]]:
    """Train ``cfg`` once per seed (``model-s<seed>.pt``) in ``jobs`` spawned processes; summaries in seed order."""
    jobs = jobs or min(len(seeds), mp.cpu_count() or 1)
    ctx = mp.get_context("spawn")
    with safe_worker_path(), ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = [pool.submit(_run_one, cfg.model_copy(update={"seed": s}).model_dump(),
                               str(seed_output(output, s)), safetensors) for s in seeds]
        return [f.result() for f in futures]
