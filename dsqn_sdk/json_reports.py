"""The JSON documents the ``qsnn`` commands print with ``--json``: one pydantic model each.

:data:`REPORTS` maps each command to its model; ``Model.model_json_schema()`` is its JSON Schema (the
documentation's "JSON reports" page is generated from these). Top-level fields are closed
(``extra="forbid"``): a renamed or removed field fails the test that loads every command's output
into its model. Fields are added in any release and renamed or removed only in a minor release (see
the version policy).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, RootModel

from .experiments.sweep import SweepResult
from .format.model import TuningRecord
from .platform_table.report import BenchReport
from .runner.report import RunReport


class _Doc(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Issue(_Doc):
    """One problem found in a .qsnn file."""

    code: str = Field(description="error code, QSNN-E001 ... QSNN-E026 (see the format specification)")
    path: str = Field(description="HDF5 path of the offending item, e.g. /network/layers/0/threshold")
    message: str
    hint: str = Field(description="what to do about it")


class CheckReport(_Doc):
    """``qsnn check --json`` (and ``qsnn inspect --json`` for an invalid file)."""

    file: str
    valid: bool
    issues: list[Issue]


class InspectReport(_Doc):
    """``qsnn inspect --json`` for a valid file: the file's summary (``dsqn_sdk.format.summary.summarize``)."""

    file: str
    format_version: str
    producer: dict[str, Any]
    created_utc: str | None
    model: dict[str, Any]
    content_sha256: str | None
    task: dict[str, Any]
    layer_sizes: list[int]
    layers: list[dict[str, Any]] = Field(description="per layer: index, name, op, shapes, reset, lambda, scale, "
                                                     "thresholds (integer and float domain), beta, bias, weight "
                                                     "statistics")
    quantization: dict[str, Any]
    timing: dict[str, Any]
    encoding: dict[str, Any]
    decoding: dict[str, Any]
    provenance: dict[str, Any]
    unknown_items: list[str] = Field(description="optional items this reader does not know (kept on rewrite)")


class BackendEntry(_Doc):
    """One registered backend."""

    name: str
    target: str = Field(description="the entry point, module:Class")
    distribution: str
    available: bool
    reason: str | None = Field(description="why it is unavailable (None when available)")
    description: str


BackendsReport = RootModel[list[BackendEntry]]
"""``qsnn backends --json``: a list of entries"""


class ConformanceCase(_Doc):
    name: str
    status: str = Field(description="pass, fail, error or skip")
    max_abs_error: float | None
    spike_mismatches: int
    detail: str
    paths: list[str] = Field(description="the call paths exercised: infer(spike_lists), infer(raster), infer_batch")


class ConformanceReport(_Doc):
    """``qsnn conformance --json``."""

    backend: str
    tolerance_class: str
    vectors_dir: str
    passed: bool
    counts: dict[str, int] = Field(description="cases per status: pass, fail, error, skip")
    results: list[ConformanceCase]


class EvaluationRecord(_Doc):
    """One greedy evaluation round during training (also how checkpoints store their evaluation history)."""

    episode: int = Field(description="training episodes finished before it")
    step: int = Field(description="env steps taken before it")
    mean: float
    std: float
    wall_s: float
    cpu_s: float

    def to_dict(self) -> dict[str, float]:
        return self.model_dump()

    @classmethod
    def from_stored(cls, row: dict | list) -> "EvaluationRecord":
        """From a checkpoint: a dict, or the positional row [episode, step, mean, std, wall_s, cpu_s] of 0.1."""
        if isinstance(row, dict):
            return cls.model_validate(row)
        return cls.model_validate(dict(zip(("episode", "step", "mean", "std", "wall_s", "cpu_s"), row)))


class TrainReport(_Doc):
    """``qsnn train --json`` (a list of these with ``--seeds``)."""

    env_id: str
    seed: int
    episodes: int
    steps: int
    updates: int
    wall_s: float
    cpu_s: float
    best_eval_mean: float | None
    best_eval_episode: int
    best_eval_step: int
    first_solved: dict[str, float] | None = Field(description="the first evaluation at or above the task's "
                                                              "reward threshold")
    reward_threshold: float | None
    last_eval: EvaluationRecord | None
    recent_return_mean: float | None = Field(description="mean of the last 10 training returns")
    output: str
    last_checkpoint: str | None = Field(description="the resumable <stem>.last.pt; None for --method distill")
    stopped_by_reward: bool
    distill: dict[str, Any] | None = Field(None, description="with --method distill: the teacher (file, steps, "
                                                             "best_eval_mean), lookahead, best_round, "
                                                             "states_labelled and per-round records")
    final_eval: dict[str, float] | None = Field(None, description="with --final-eval N: the best checkpoint "
                                                                  "over N fresh seeds")


class ConvertReport(_Doc):
    """``qsnn convert --json``."""

    source: str
    output: str | None
    settings: dict[str, Any] = Field(description="lambda, max_mode, rounding, timing_mode, generator, T_sim, "
                                                 "env_id, layer_sizes")
    layers: list[dict[str, Any]] = Field(description="per layer: name, shape, max_abs_weight, max_used, scale, "
                                                     "clipped_fraction, zero_fraction, threshold_float, "
                                                     "threshold_int, spiking, lambda")
    warnings: list[str]
    notes: list[str]
    fidelity: dict[str, Any] | None = Field(description="the fidelity check (status, action_agreement, "
                                                        "potential_error_max, ...); None with "
                                                        "--check-observations 0")
    plots: list[str] | None = Field(None, description="with --plot: the figure files written")


class ExportNirReport(_Doc):
    """``qsnn export-nir --json``."""

    source: str
    output: str
    convention: dict[str, Any] = Field(description="the declared NIR convention: name, dt, tau, r, v_leak, ...")
    lost: list[str] = Field(description="what NIR cannot express (kept in the graph's metadata['qsnn'])")
    portable: bool = Field(description="written with --portable or --reader: only what the tested NIR readers share")
    corrections: list[str] = Field(description="the --reader library's documented corrections applied to the graph")


class ImportNirReport(_Doc):
    """``qsnn import-nir --json``."""

    source: str
    output: str
    value_sources: dict[str, str] = Field(description="per setting: where its value came from (metadata, "
                                                      "option, graph, 'writer LIB' for --writer, or assumed)")
    restored_from_metadata: bool
    notes: list[str]
    lost: list[str] = Field(description="what the graph held that the .qsnn file cannot")


class TuneValidation(_Doc):
    episodes: int
    input_mean_return: float
    tuned_mean_return: float


class TuneReport(_Doc):
    """``qsnn tune --json``."""

    model: str
    output: str
    backend: str
    sweeps: list[TuningRecord] = Field(description="one per tuned layer, as stored in /provenance@tuning_json")
    validation: TuneValidation | None = Field(None, description="with --validate N")


class FinetuneSelection(_Doc):
    iteration: int = Field(description="evolution-strategy iteration (0: the input)")
    mean_return: float = Field(description="mean return of that iteration's network over the selection set")


class FinetuneReport(_Doc):
    """``qsnn finetune --json``."""

    model: str
    output: str
    backend: str
    selections: list[FinetuneSelection]
    chosen_iteration: int = Field(description="the iteration whose network was written (0: no iteration beat "
                                              "the input)")
    input_mean_return: float
    chosen_mean_return: float = Field(description="on the selection set, which took part in the choice: "
                                                  "optimistic; evaluate on fresh seeds with qsnn run")
    record: TuningRecord = Field(description="the run, as stored in /provenance@tuning_json")


class RunAllReport(_Doc):
    """``qsnn run --json`` without a MODEL: every shipped model."""

    runs: list[RunReport]


REPORTS: dict[str, type[BaseModel]] = {
    "inspect": InspectReport,
    "check": CheckReport,
    "backends": BackendsReport,
    "conformance": ConformanceReport,
    "train": TrainReport,
    "convert": ConvertReport,
    "export-nir": ExportNirReport,
    "import-nir": ImportNirReport,
    "run": RunReport,
    "tune": TuneReport,
    "finetune": FinetuneReport,
    "bench": BenchReport,
    "sweep": SweepResult,
}
"""command -> the model of its ``--json`` document"""
