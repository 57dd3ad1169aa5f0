"""Run a grid of jobs through an executor with a resumable journal.

:func:`run_grid` is the whole life of an experiment: read the journal, run only the jobs without a
successful record (failed ones are tried again), append each record the moment its job finishes,
and rewrite the journal in grid order at the end. Run again with the same grid after a crash or a
``kill -9`` and it picks up where it stopped; the journal and the records it returns are then the
same as those of a run that was never interrupted.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .executors import Executor, LocalExecutor
from .jobs import Job, JobRecord
from .journal import Journal

JOURNAL_NAME = "journal.jsonl"


class GridError(ValueError):
    """The grid itself is unusable (two jobs with the same key)."""


@dataclass
class GridResult:
    """Records in grid order, plus how many came from the journal of an earlier run."""

    records: list[JobRecord]
    resumed: int
    journal: Path

    @property
    def failed(self) -> list[JobRecord]:
        return [r for r in self.records if r.status == "failed"]

    def failure_lines(self) -> list[str]:
        return [f"{', '.join(f'{k}={v}' for k, v in r.point.items())}: {r.error}" for r in self.failed]


def run_grid(jobs: Sequence[Job], journal_path: str | os.PathLike[str], executor: Executor | None = None, *,
             progress: bool = False, description: str = "jobs") -> GridResult:
    """Run ``jobs`` (skipping those already journaled as ok) and return every job's record in grid order."""
    keys = [job.key for job in jobs]
    if len(set(keys)) != len(keys):
        raise GridError("two grid points give the same job (same model, backend, settings and seeds)")
    journal = Journal(journal_path)
    known = journal.load()
    todo = [job for job in jobs if known.get(job.key) is None or known[job.key].status != "ok"]
    resumed = len(jobs) - len(todo)
    executor = executor or LocalExecutor()
    bar = _progress_bar(len(jobs), resumed, description) if progress else None
    try:
        for record in executor.run(todo):
            journal.append(record)
            known[record.key] = record
            if bar is not None:
                bar.update(1)
                if record.status == "failed":
                    bar.write(f"failed: {', '.join(f'{k}={v}' for k, v in record.point.items())}: {record.error}")
    finally:
        if bar is not None:
            bar.close()
    in_grid = set(keys)
    ordered = [known[key] for key in keys]
    others = [r for key, r in known.items() if key not in in_grid]  # records of other grids stay, after ours
    journal.compact(ordered + others)
    return GridResult(records=ordered, resumed=resumed, journal=journal.path)


def backend_problem(name: str) -> str | None:
    """Why backend ``name`` cannot be used here (unknown or unavailable, with the reason), or None."""
    from ..registry import list_backends

    infos = {info.name: info for info in list_backends()}
    if name not in infos:
        return f"unknown backend '{name}'; registered: {', '.join(sorted(infos)) or 'none'}"
    if not infos[name].available:
        return f"backend '{name}' is unavailable: {infos[name].reason}"
    return None


def _progress_bar(total: int, done: int, description: str):
    from tqdm import tqdm

    return tqdm(total=total, initial=done, desc=description, unit="job", file=sys.stderr, leave=False,
                disable=None)
