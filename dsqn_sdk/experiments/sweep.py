"""The lambda ablation: convert a checkpoint at every grid point, optionally tune, evaluate, compare.

Grid: lambda x max mode x rounding (x tuned). Every point is one job of the experiment engine:

1. the checkpoint is converted with the converter's library functions at that point's settings,
   and the .qsnn is kept under ``OUT/points/``;
2. with ``tune``, the hidden-layer thresholds are tuned on the backend (``tune_episodes``
   episodes on env seeds ``seed + 50000 ..``, apart from the evaluation seeds);
3. the model runs ``episodes`` greedy episodes on env seeds ``seed .. seed + episodes - 1``, the
   same at every point (common random numbers), so differences between points are not seed noise;
4. action agreement with the float network is measured on the same ``agreement_observations``
   observations at every point (visited by the float network's greedy policy; converter fidelity check);
5. the clipped fraction of every layer comes from the conversion.

A point whose conversion (or run) fails is recorded as failed with the reason; the others are kept.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from ..atomic_write import check_writable_folder, write_text_atomic
from ..input_files import file_sha256
from .engine import JOURNAL_NAME, backend_problem, run_grid
from .executors import Executor
from .jobs import Job, canonical_json
from .tables import Table, fmt

MAX_MODES = ("per-layer", "global")
ROUNDINGS = ("floor", "nearest")
TUNE_SEED_OFFSET = 50_000
"""tuning inside a sweep uses env seeds seed + 50000 + i, apart from the evaluation seeds seed + i"""
AGREEMENT_OBSERVATIONS = 300
RESULT_NAME = "sweep.json"
TASK = "dsqn_sdk.experiments.sweep:evaluate_sweep_point"


class SweepInputError(ValueError):
    """A sweep request that cannot run (empty or non-positive lambda grid, unknown mode or backend)."""


class SweepCheckpointError(SweepInputError):
    """The checkpoint itself cannot be loaded (missing, not a checkpoint, no architecture)."""


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep; :func:`sweep_jobs` turns it into one job per grid point."""

    checkpoint: str
    lambdas: Sequence[float]
    max_modes: Sequence[str] = ("per-layer",)
    roundings: Sequence[str] = ("floor",)
    tune: bool = False
    backend: str = "emulator"
    episodes: int = 20
    seed: int = 0
    tune_episodes: int = 5
    agreement_observations: int = AGREEMENT_OBSERVATIONS
    backend_options: dict[str, Any] | None = None
    """keyword arguments of the backend's constructor (``qsnn sweep --backend-opt KEY=VALUE``)"""

    def check(self) -> None:
        if not self.lambdas:
            raise SweepInputError("the lambda grid is empty")
        for lam in self.lambdas:
            if not (math.isfinite(lam) and lam > 0):
                raise SweepInputError(f"lambda {lam:g} is not a finite number > 0")
        if len(set(self.lambdas)) != len(self.lambdas):
            raise SweepInputError(f"lambda grid {list(self.lambdas)} names a value twice")
        for mode in self.max_modes:
            if mode not in MAX_MODES:
                raise SweepInputError(f"unknown max mode {mode!r}; known: {', '.join(MAX_MODES)}")
        for rounding in self.roundings:
            if rounding not in ROUNDINGS:
                raise SweepInputError(f"unknown rounding {rounding!r}; known: {', '.join(ROUNDINGS)}")
        if not self.max_modes or not self.roundings:
            raise SweepInputError("no max mode or no rounding to sweep")
        if self.episodes < 1 or self.tune_episodes < 1 or self.agreement_observations < 1:
            raise SweepInputError("episodes, tune episodes and agreement observations must be >= 1")


def point_label(lam: float, max_mode: str, rounding: str, tuned: bool) -> str:
    return f"lam{lam:g}_{max_mode}_{rounding}" + ("_tuned" if tuned else "")


def sweep_jobs(spec: SweepSpec, out_dir: str | os.PathLike[str]) -> list[Job]:
    """One job per (max mode, rounding, lambda), in that nesting order."""
    sha = file_sha256(spec.checkpoint)
    points = Path(out_dir) / "points"
    jobs = []
    for max_mode in spec.max_modes:
        for rounding in spec.roundings:
            for lam in spec.lambdas:
                point = {"lambda": float(lam), "max_mode": max_mode, "rounding": rounding, "tuned": spec.tune}
                params = {"checkpoint_sha256": sha, "lam": float(lam), "max_mode": max_mode, "rounding": rounding,
                          "tune": spec.tune, "tune_episodes": spec.tune_episodes if spec.tune else 0,
                          "backend": spec.backend, "episodes": spec.episodes, "seed": spec.seed,
                          "agreement_observations": spec.agreement_observations}
                if spec.backend_options:
                    params["backend_options"] = dict(spec.backend_options)
                qsnn = points / f"{point_label(lam, max_mode, rounding, spec.tune)}.qsnn"
                jobs.append(Job(task=TASK, params=params, point=point,
                                inputs={"checkpoint": str(spec.checkpoint), "qsnn_out": str(qsnn)}))
    return jobs


def evaluate_sweep_point(*, checkpoint_sha256: str, lam: float, max_mode: str, rounding: str, tune: bool,
                         tune_episodes: int, backend: str, episodes: int, seed: int, agreement_observations: int,
                         checkpoint: str, qsnn_out: str, backend_options: dict[str, Any] | None = None
                         ) -> dict[str, Any]:
    """The job of one grid point (module docstring); returns its JSON-able result."""
    from dsqn_converters import convert_checkpoint
    from dsqn_converters.fidelity import check_fidelity

    from ..format import write_qsnn
    from ..runner import run_model
    from ..tuning import tune_thresholds

    if file_sha256(checkpoint) != checkpoint_sha256:
        raise SweepInputError(f"{checkpoint} changed since the sweep started (its SHA-256 differs)")
    model, report, net = convert_checkpoint(checkpoint, lam=lam, max_mode=max_mode, rounding=rounding)
    tuning = []
    if tune:
        model, tuning = tune_thresholds(model, backend, episodes=tune_episodes, seed=seed + TUNE_SEED_OFFSET,
                                        backend_options=backend_options)
    Path(qsnn_out).parent.mkdir(parents=True, exist_ok=True)
    write_qsnn(model, qsnn_out)
    run = run_model(model, backend, episodes=episodes, seed=seed, num_envs=episodes,
                    backend_options=backend_options)
    fidelity = check_fidelity(net, model, n_observations=agreement_observations, seed=seed, backend=backend)
    rewards = [float(ep.reward) for ep in run.episodes]
    return {
        "rewards": rewards, "reward_mean": run.summary.mean_reward, "reward_std": run.summary.std_reward,
        "action_agreement": fidelity.get("action_agreement"),
        "agreement_observations": fidelity.get("n_observations"),
        "layers": [s.name for s in report.layers],
        "clipped_fraction": [s.clipped_fraction for s in report.layers],
        "threshold_scales": [r.chosen for r in tuning],
        "warnings": list(report.warnings),
        "qsnn": str(Path("points") / Path(qsnn_out).name),
    }


class SweepPoint(BaseModel):
    """One row of the sweep result."""

    lam: float
    max_mode: str
    rounding: str
    tuned: bool
    status: str
    error: str | None = None
    reward_mean: float | None = None
    reward_std: float | None = None
    rewards: list[float] = []
    action_agreement: float | None = None
    layers: list[str] = []
    clipped_fraction: list[float] = []
    threshold_scales: list[float] = []
    """with tuning: the chosen threshold scale of each hidden layer"""
    qsnn: str | None = None


class SweepResult(BaseModel):
    """Everything ``qsnn sweep`` reports; its JSON is the sweep's output file."""

    checkpoint: str
    checkpoint_sha256: str
    backend: str
    episodes: int
    env_seeds: list[int]
    agreement_observations: int
    tune: bool
    points: list[SweepPoint]

    @property
    def failed(self) -> list[SweepPoint]:
        return [p for p in self.points if p.status != "ok"]

    def table(self) -> Table:
        n_layers = max((len(p.layers) for p in self.points), default=0)
        names = next((p.layers for p in self.points if p.layers), [f"layer{k}" for k in range(n_layers)])
        headers = ["lambda", "max", "rounding", "tuned", "reward mean", "reward std", "agreement",
                   *[f"clipped {n}" for n in names]]
        rows = []
        for p in self.points:
            clipped = [f"{c:.1%}" for c in p.clipped_fraction] or ["-"] * n_layers
            if p.status != "ok":
                rows.append([f"{p.lam:g}", p.max_mode, p.rounding, "yes" if p.tuned else "no",
                             f"failed: {p.error}", "", "", *([""] * n_layers)])
                continue
            rows.append([f"{p.lam:g}", p.max_mode, p.rounding, "yes" if p.tuned else "no", fmt(p.reward_mean, 4),
                         fmt(p.reward_std, 3), "-" if p.action_agreement is None else f"{p.action_agreement:.1%}",
                         *clipped])
        return Table(headers, rows)

    def to_json(self) -> str:
        return canonical_json(self.model_dump()) + "\n"


def _summarise(spec: SweepSpec, sha: str, records) -> SweepResult:
    points = []
    for rec in records:
        base = dict(lam=rec.point["lambda"], max_mode=rec.point["max_mode"], rounding=rec.point["rounding"],
                    tuned=rec.point["tuned"], status=rec.status)
        if rec.status != "ok":
            points.append(SweepPoint(**base, error=rec.error))
            continue
        r = rec.result
        points.append(SweepPoint(**base, reward_mean=r["reward_mean"], reward_std=r["reward_std"],
                                 rewards=r["rewards"], action_agreement=r["action_agreement"], layers=r["layers"],
                                 clipped_fraction=r["clipped_fraction"], threshold_scales=r["threshold_scales"],
                                 qsnn=r["qsnn"]))
    return SweepResult(checkpoint=Path(spec.checkpoint).name, checkpoint_sha256=sha, backend=spec.backend,
                       episodes=spec.episodes, env_seeds=list(range(spec.seed, spec.seed + spec.episodes)),
                       agreement_observations=spec.agreement_observations, tune=spec.tune, points=points)


def check_sweep_inputs(spec: SweepSpec) -> None:
    """Everything that can be checked before the first job: the grid, the checkpoint, the backend."""
    spec.check()
    from dsqn_converters import ConversionError, load_float_network

    try:
        load_float_network(spec.checkpoint)
    except (ConversionError, OSError) as exc:
        message = str(exc)
        raise SweepCheckpointError(message if spec.checkpoint in message else f"{spec.checkpoint}: {message}") \
            from None
    problem = backend_problem(spec.backend)
    if problem:
        raise SweepInputError(problem)
    if spec.backend_options:
        from ..backend import BackendOptionError
        from ..registry import check_backend_options, get_backend_class

        try:
            check_backend_options(spec.backend, get_backend_class(spec.backend), spec.backend_options)
        except BackendOptionError as exc:
            raise SweepInputError(str(exc)) from None


def run_sweep(spec: SweepSpec, out_dir: str | os.PathLike[str], executor: Executor | None = None, *,
              progress: bool = False) -> SweepResult:
    """Run (or resume) the sweep into ``out_dir``; writes ``out_dir/sweep.json`` atomically and returns it."""
    check_sweep_inputs(spec)
    out = check_writable_folder(out_dir)
    jobs = sweep_jobs(spec, out)
    grid = run_grid(jobs, out / JOURNAL_NAME, executor, progress=progress, description="sweep")
    result = _summarise(spec, jobs[0].params["checkpoint_sha256"], grid.records)
    write_text_atomic(out / RESULT_NAME, result.to_json())
    return result
