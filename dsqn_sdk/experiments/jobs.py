"""Evaluation jobs: what one grid point runs, how it is keyed, and what it records.

A :class:`Job` names a task (``"module:function"``, importable in a fresh Python), the hashed
``params`` that determine its result (model bytes hash, backend, settings, seeds) and unhashed
``inputs`` that only say where things are (file paths). Its :attr:`Job.key` is the SHA-256 of the
task and the params in canonical JSON, so the same point of the same experiment has the same key on
any machine, in any folder, under any executor.

A task may have a batched form: a ``batched`` attribute on the task function, taking a list of
``{**params, **inputs}`` (one per job) and returning one result per job, in order. Executors hand a
worker a group of such jobs (:func:`group_jobs`) and :func:`execute_group` runs the group in one call,
so a backend can serve several jobs at once (the tune's candidates in lock-step); every job still
gets its own record, so the journal does not depend on how the jobs were grouped.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

JobStatus = Literal["ok", "failed"]


def canonical_json(value: Any) -> str:
    """JSON with sorted keys and no spaces: the same value always gives the same text."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True)
class Job:
    """One evaluation: ``task(**params, **inputs)`` returns a JSON-able dict."""

    task: str
    """``"package.module:function"``"""
    params: dict[str, Any]
    """everything the result depends on; hashed into :attr:`key`"""
    point: dict[str, Any]
    """the grid point, for reports and error messages"""
    inputs: dict[str, Any] = field(default_factory=dict)
    """where things are (paths); not hashed"""

    @property
    def key(self) -> str:
        return hashlib.sha256(canonical_json({"task": self.task, "params": self.params}).encode()).hexdigest()

    def describe(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.point.items())


class JobRecord(BaseModel):
    """The journal line of one finished job."""

    model_config = ConfigDict(frozen=True)

    key: str
    point: dict[str, Any]
    status: JobStatus
    result: dict[str, Any] | None = None
    error: str | None = None

    def to_line(self) -> bytes:
        return (canonical_json(self.model_dump()) + "\n").encode("utf-8")


def _clean(value: Any) -> Any:
    """A JSON round trip of ``value`` with non-finite floats as None, so every executor returns the same."""
    def scrub(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {str(k): scrub(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [scrub(x) for x in v]
        return v
    return json.loads(canonical_json(scrub(value)))


def resolve_task(task: str):
    module, _, attr = task.partition(":")
    return getattr(importlib.import_module(module), attr)


BatchedTask = Callable[[list[dict[str, Any]]], list[dict[str, Any]]]


def batched_form(task: str) -> BatchedTask | None:
    """The task's batched form, or None (no such form, or the task cannot be imported here)."""
    try:
        return getattr(resolve_task(task), "batched", None)
    except Exception:  # importable on the workers only: its jobs run one by one and report the error there
        return None


def group_jobs(jobs: Sequence[Job], parts: int) -> list[list[Job]]:
    """Groups for workers: the jobs of each task with a batched form in ``parts`` contiguous groups of
    near-equal size (grid order kept), every other job alone."""
    groups: list[list[Job]] = []
    batchable: dict[str, list[Job]] = {}
    for job in jobs:
        if batched_form(job.task) is None:
            groups.append([job])
        else:
            batchable.setdefault(job.task, []).append(job)
    for same_task in batchable.values():
        size, extra = divmod(len(same_task), min(parts, len(same_task)))
        start = 0
        for i in range(min(parts, len(same_task))):
            end = start + size + (i < extra)
            groups.append(same_task[start:end])
            start = end
    return groups


def _error_text(exc: Exception) -> str:
    where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
    origin = f" (at {Path(where.filename).name}:{where.lineno})" if where else ""
    return f"{type(exc).__name__}: {exc}{origin}"


def execute_job(job: Job) -> JobRecord:
    """Run one job here; an exception becomes a failed record carrying its message (the run goes on)."""
    try:
        result = resolve_task(job.task)(**job.params, **job.inputs)
        return JobRecord(key=job.key, point=job.point, status="ok", result=_clean(result))
    except Exception as exc:  # a job's failure is data: it is journaled with its grid point
        return JobRecord(key=job.key, point=job.point, status="failed", error=_error_text(exc))


def execute_group(jobs: Sequence[Job]) -> list[JobRecord]:
    """Run a group from :func:`group_jobs` here: in one call of the task's batched form if it has one
    (an exception then fails every job of the group, with its message), else one job after another."""
    run_many = batched_form(jobs[0].task) if len({job.task for job in jobs}) == 1 else None
    if run_many is None:
        return [execute_job(job) for job in jobs]
    try:
        results = run_many([{**job.params, **job.inputs} for job in jobs])
        if len(results) != len(jobs):
            raise RuntimeError(f"the batched form of {jobs[0].task} returned {len(results)} results "
                               f"for {len(jobs)} jobs")
        return [JobRecord(key=job.key, point=job.point, status="ok", result=_clean(result))
                for job, result in zip(jobs, results)]
    except Exception as exc:  # as execute_job: the failure is journaled with each job's grid point
        return [JobRecord(key=job.key, point=job.point, status="failed", error=_error_text(exc)) for job in jobs]
