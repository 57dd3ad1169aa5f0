"""The experiment engine under ``qsnn sweep``, ``qsnn bench`` and ``qsnn tune``.

A grid of :class:`Job` (each keyed by a hash of model bytes, backend, settings and seeds) runs
through an executor (``local`` processes or ``ray``); every finished job is appended to a journal on
disk, so a killed run resumes with the same command and ends with the result of an uninterrupted one.
"""

from ..input_files import file_sha256
from .engine import JOURNAL_NAME, GridError, GridResult, run_grid
from .executors import (
    EXECUTORS,
    Executor,
    ExecutorError,
    ExecutorOptionError,
    LocalExecutor,
    RayExecutor,
    check_executor_options,
    check_ray_address,
    make_executor,
)
from .jobs import Job, JobRecord, canonical_json, execute_job
from .journal import Journal, JournalError

__all__ = [
    "EXECUTORS", "JOURNAL_NAME", "Executor", "ExecutorError", "ExecutorOptionError", "GridError", "GridResult",
    "Job", "JobRecord", "Journal", "JournalError", "LocalExecutor", "RayExecutor", "canonical_json",
    "check_executor_options", "check_ray_address", "execute_job", "file_sha256", "make_executor", "run_grid",
]
