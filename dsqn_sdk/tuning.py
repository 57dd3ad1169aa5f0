"""Threshold tuning on the target backend: the paper's sequential grid search, recorded in the file.

The paper sweeps the LIF thresholds on the chip because quantisation changes the weight
distribution, so a threshold scaled from the float model is not necessarily the best one there.
:func:`tune_thresholds` does the same on any registered backend:

1. hidden layers are tuned one at a time, in the order given (default: first to last);
2. for layer k, every threshold of that layer is multiplied by each candidate scale while the
   other layers keep their current thresholds (the ones already tuned included), and the model
   runs ``episodes`` greedy episodes on the backend, with the same env seeds
   ``seed .. seed + episodes - 1`` for every candidate;
3. the scale with the highest mean return is kept; on a tie, the one closest to 1 (the least
   change). Scale 1 is always a candidate, so on those seeds the result is never worse than
   the input;
4. each layer's sweep is appended to ``/provenance@tuning_json`` as a
   :class:`~dsqn_sdk.format.TuningRecord` (parameter ``threshold_scale.<k>``).

A sweep fits to its seeds: with few episodes the best scale partly reflects noise.
:func:`holdout_returns` runs the input and the tuned model on other seeds to show whether the
gain holds (``qsnn tune --validate N``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from .backend import Backend
from .format import QSNNModel, TuningRecord, utc_now
from .registry import get_backend
from .runner import resolve_model, run_model

DEFAULT_SCALES = tuple(round(0.5 + 0.1 * i, 1) for i in range(11))
"""0.5, 0.6, ..., 1.5"""
HOLDOUT_SEED_OFFSET = 100_000
"""validation episodes use env seeds seed + 100000 + i, away from the sweep's seed .. seed + episodes - 1"""


class TuningInputError(ValueError):
    """A tuning request that cannot run (bad layer index, bad scale, too few episodes)."""


def hidden_layers(model: QSNNModel) -> list[int]:
    """Indices of the spiking layers (all but the readout)."""
    return [k for k, layer in enumerate(model.layers) if layer.meta.spiking]


def with_threshold_scale(model: QSNNModel, layer: int, scale: float) -> QSNNModel:
    """A copy of ``model`` whose layer ``layer`` has every threshold multiplied by ``scale``."""
    layers = list(model.layers)
    old = layers[layer]
    layers[layer] = dataclasses.replace(old, threshold=(old.threshold * np.float32(scale)).astype(np.float32))
    return dataclasses.replace(model, layers=layers, metadata=model.metadata.model_copy(deep=True))


def _check_request(model: QSNNModel, layers: Sequence[int], scales: Sequence[float], episodes: int) -> None:
    spiking = hidden_layers(model)
    if not layers:
        raise TuningInputError("no layer to tune: the model has no hidden (spiking) layer" if not spiking
                               else "no layer to tune")
    for k in layers:
        if k not in spiking:
            why = "the non-spiking readout" if 0 <= k < len(model.layers) else "not a layer of this model"
            raise TuningInputError(f"layer {k} is {why}; its hidden layers are "
                                   f"{', '.join(map(str, spiking)) or 'none'}")
    if len(set(layers)) != len(layers):
        raise TuningInputError(f"layers {list(layers)} name a layer twice")
    if not scales:
        raise TuningInputError("no threshold scales to try")
    for s in scales:
        if not (math.isfinite(s) and s > 0):
            raise TuningInputError(f"threshold scale {s:g} is not a finite number > 0")
    if episodes < 1:
        raise TuningInputError(f"episodes must be >= 1, got {episodes}")


def _best(scales: Sequence[float], means: Sequence[float]) -> float:
    top = max(means)
    return min((s for s, m in zip(scales, means) if m == top), key=lambda s: (abs(s - 1.0), s))


def tune_thresholds(model: QSNNModel | str, backend: str | Backend = "emulator", *, layers: Sequence[int] | None = None,
                    scales: Sequence[float] = DEFAULT_SCALES, episodes: int = 5, seed: int = 0,
                    progress: Callable[[int, float, float], None] | None = None
                    ) -> tuple[QSNNModel, list[TuningRecord]]:
    """Sweep the hidden-layer thresholds (module docstring); returns (tuned model, one record per layer).

    ``progress(layer, scale, mean_return)`` is called after each candidate. Raises
    :class:`TuningInputError` for a bad request, and the backend's errors as they come. ``model`` is a
    :class:`QSNNModel`, a .qsnn path or a shipped name.
    """
    model, _ = resolve_model(model)
    layers = list(hidden_layers(model) if layers is None else layers)
    scales = sorted({float(s) for s in scales} | {1.0})
    _check_request(model, layers, scales, episodes)
    be = get_backend(backend) if isinstance(backend, str) else backend
    current = model
    records: list[TuningRecord] = []
    try:
        for k in layers:
            means = []
            for s in scales:
                report = run_model(with_threshold_scale(current, k, s), be, episodes=episodes, seed=seed)
                means.append(report.summary.mean_reward)
                if progress is not None:
                    progress(k, s, means[-1])
            chosen = _best(scales, means)
            current = with_threshold_scale(current, k, chosen)
            records.append(TuningRecord(
                parameter=f"threshold_scale.{k}", values=scales, backend=be.name, metric="mean_return",
                results=means, chosen=chosen, created_utc=utc_now(),
                note=f"layer {k} thresholds x scale, other layers as tuned so far; {episodes} greedy episodes, "
                     f"env seeds {seed}..{seed + episodes - 1}"))
    finally:
        if isinstance(backend, str):
            be.close()
    current.metadata.provenance.tuning = [*model.metadata.provenance.tuning, *records]
    return current, records


def holdout_returns(models: Sequence[QSNNModel], backend: str | Backend = "emulator", *, episodes: int,
                    seed: int = 0) -> list[float]:
    """Mean return of each model over the same ``episodes`` held-out episodes (env seeds seed + 100000 + i)."""
    if episodes < 1:
        raise TuningInputError(f"validation episodes must be >= 1, got {episodes}")
    return [run_model(m, backend, episodes=episodes, seed=seed + HOLDOUT_SEED_OFFSET).summary.mean_reward
            for m in models]
