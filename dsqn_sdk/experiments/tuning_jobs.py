"""Threshold tuning as engine jobs: the paper's sequential search, each stage's candidates in parallel.

The search itself is :func:`dsqn_sdk.tuning.sequential_search`, the one that
:func:`dsqn_sdk.tuning.tune_thresholds` runs in process (same candidates, seeds, choice rule and
records); here each stage's candidates are engine jobs. Stages are the hidden layers in order;
within a stage every candidate scale is one job
(the model with the earlier stages' chosen scales applied and this layer's thresholds x the
candidate, run for ``episodes`` greedy episodes on env seeds ``seed ..``). A stage waits for the one
before it, since its jobs depend on that stage's choice. Every finished candidate is journaled, so a
killed tune resumes with the same command; workers and executors do not change the result.

The task has a batched form, :func:`evaluate_candidates`: each worker gets a contiguous group of a
stage's candidates (all of them with one worker) and runs them in lock-step through
:func:`dsqn_sdk.tuning.lockstep_mean_returns` on one backend, so on SpiNNaker2 one chip run serves
many candidates x episodes, as in the library tune.

The model is read once, at the start (:mod:`.model_inputs`): jobs that run in this process (one
local worker) take it from memory; worker processes read the file and check its hash.

The tuning records' ``created_utc`` is the time each record is made; everything else in the records,
the journal and the tuned model is the same for an interrupted and an uninterrupted tune.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..format import QSNNModel, TuningRecord, read_qsnn, write_qsnn
from ..input_files import file_sha256
from ..tuning import (
    DEFAULT_SCALES,
    TuningInputError,
    lockstep_mean_returns,
    sequential_search,
    tuning_request,
    with_threshold_scale,
)
from .engine import run_grid
from .executors import Executor
from .jobs import Job, JobRecord, canonical_json
from .journal import Journal
from .model_inputs import ModelFile, held_in_memory, job_model, open_model_file

TASK = "dsqn_sdk.experiments.tuning_jobs:evaluate_candidate"


class TuningJobError(RuntimeError):
    """A candidate's evaluation failed; the message names the layer and scale."""


def evaluate_candidate(*, model_sha256: str, backend: str, applied: list[list[float]], layer: int, scale: float,
                       episodes: int, seed: int, model_path: str,
                       backend_options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Mean return of the input model with ``applied`` [(layer, scale), ...] and then ``layer`` x ``scale``."""
    return evaluate_candidates([dict(model_sha256=model_sha256, backend=backend, applied=applied, layer=layer,
                                     scale=scale, episodes=episodes, seed=seed, model_path=model_path,
                                     backend_options=backend_options)])[0]


def evaluate_candidates(calls: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """:func:`evaluate_candidate` for each of ``calls``; the calls of one stage (all but the scale alike)
    run in lock-step on one backend."""
    by_stage: dict[str, list[int]] = {}
    for i, call in enumerate(calls):
        by_stage.setdefault(canonical_json({k: v for k, v in call.items() if k != "scale"}), []).append(i)
    means = [0.0] * len(calls)
    for indices in by_stage.values():
        for i, mean in zip(indices, _stage_means([calls[i] for i in indices])):
            means[i] = mean
    return [{"mean_return": mean} for mean in means]


evaluate_candidate.batched = evaluate_candidates  # type: ignore[attr-defined]


def _stage_means(calls: list[dict[str, Any]]) -> list[float]:
    from ..registry import get_backend

    first = calls[0]
    model = job_model(first["model_path"], first["model_sha256"], TuningJobError, "tune")
    for k, s in first["applied"]:
        model = with_threshold_scale(model, int(k), s)
    variants = [with_threshold_scale(model, first["layer"], call["scale"]) for call in calls]
    be = get_backend(first["backend"], **(first.get("backend_options") or {}))
    try:
        return lockstep_mean_returns(variants, be, episodes=first["episodes"], seed=first["seed"])
    finally:
        be.close()


def stage_jobs(sha: str, model_path: str, backend: str, applied: list[tuple[int, float]], layer: int,
               scales: Sequence[float], episodes: int, seed: int,
               backend_options: dict[str, Any] | None = None) -> list[Job]:
    params = {"model_sha256": sha, "backend": backend, "applied": [[k, c] for k, c in applied], "layer": layer,
              "episodes": episodes, "seed": seed}
    if backend_options:
        params["backend_options"] = dict(backend_options)
    return [Job(task=TASK, point={"layer": layer, "scale": s}, inputs={"model_path": model_path},
                params={**params, "scale": s}) for s in scales]


def tune_on_engine(model: QSNNModel | ModelFile | str | os.PathLike[str], backend: str = "emulator", *,
                   journal: str | os.PathLike[str], layers: Sequence[int] | None = None,
                   scales: Sequence[float] = DEFAULT_SCALES, episodes: int = 5, seed: int = 0,
                   executor: Executor | None = None, progress: bool = False,
                   on_stage: Callable[[TuningRecord], None] | None = None,
                   backend_options: dict[str, Any] | None = None) -> tuple[QSNNModel, list[TuningRecord]]:
    """Tune ``model`` with every candidate a job; returns (tuned model, records).

    ``model`` is a model, a .qsnn path or shipped name, or a :class:`~.model_inputs.ModelFile` already
    read (as ``qsnn tune`` passes it, so the file is read once). Raises
    :class:`~dsqn_sdk.tuning.TuningInputError` for a bad request before any job runs, and
    :class:`TuningJobError` naming the layer and scale of a candidate that failed.
    """
    with tempfile.TemporaryDirectory(prefix="qsnn-tune-") as scratch:
        if isinstance(model, ModelFile):
            source = model
        elif isinstance(model, QSNNModel):
            path = str(write_qsnn(model, Path(scratch) / "input.qsnn"))
            source = ModelFile(read_qsnn(path), path, file_sha256(path))
        else:  # a path or a shipped name, read in the isolated reader as every untrusted file is
            source = open_model_file(model)
        with held_in_memory(source):
            return _tune(source, backend, Path(journal), layers, scales, episodes, seed, executor, progress,
                         on_stage, backend_options)


def _tune(source: ModelFile, backend: str, journal: Path, layers, scales, episodes: int, seed: int,
          executor, progress: bool, on_stage, backend_options) -> tuple[QSNNModel, list[TuningRecord]]:
    layers, scales = tuning_request(source.model, layers, scales, episodes)
    if backend_options:
        _check_backend_options(backend, backend_options)
    all_records: list[JobRecord] = []

    def evaluate(_current: QSNNModel, applied: list[tuple[int, float]], k: int, scales: list[float]) -> list[float]:
        grid = run_grid(stage_jobs(source.sha256, source.path, backend, applied, k, scales, episodes, seed,
                                   backend_options),
                        journal, executor, progress=progress, description=f"tune layer {k}")
        all_records.extend(grid.records)
        if grid.failed:
            _drop_if_nothing_finished(journal)
            raise TuningJobError(_failure_message(k, grid.failed))
        return [r.result["mean_return"] for r in grid.records]

    tuned, records = sequential_search(source.model, layers, scales, evaluate, backend=backend, episodes=episodes,
                                       seed=seed, on_stage=on_stage)
    Journal(journal).compact(all_records)  # the stages in order, as an uninterrupted tune leaves it
    return tuned, records


def _check_backend_options(backend: str, options: dict[str, Any]) -> None:
    """A TuningInputError, before any job runs, for an option the backend does not take or a bad value."""
    from ..backend import BackendOptionError
    from ..registry import check_backend_options, get_backend_class

    try:
        check_backend_options(backend, get_backend_class(backend), options)
    except BackendOptionError as exc:
        raise TuningInputError(str(exc)) from None


def _failure_message(layer: int, failed: list[JobRecord]) -> str:
    """One clause per distinct error (a failed lock-step group fails all its candidates with one message)."""
    scales_by_error: dict[str, list[str]] = {}
    for r in failed:
        scales_by_error.setdefault(r.error or "", []).append(f"{r.point['scale']:g}")
    return "; ".join(f"layer {layer}, threshold x {', '.join(scales)}: {error}"
                     for error, scales in scales_by_error.items())


def _drop_if_nothing_finished(journal: Path) -> None:
    """A tune whose every job so far failed leaves no journal behind (nothing to resume from)."""
    if not any(r.status == "ok" for r in Journal(journal).load().values()):
        journal.unlink(missing_ok=True)
