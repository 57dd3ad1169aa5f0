"""The on-disk journal of an experiment: one JSON line per finished job.

Each record is appended with one ``write`` and an fsync as soon as its job finishes, so a run
killed at any moment (``kill -9`` included) loses at most the jobs still running. When reading, a
torn last line (no newline, or not JSON) is ignored and cut off before the next append; a broken
line anywhere else is an error naming the file and the line. The last record of a key wins. At the
end of a run :meth:`Journal.compact` rewrites the file atomically in grid order, so an interrupted
and resumed run leaves the same bytes as an uninterrupted one.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

from pydantic import ValidationError

from ..atomic_write import durable_append, write_bytes_atomic
from .jobs import JobRecord


class JournalError(ValueError):
    """The journal file is damaged somewhere other than its last line."""


class Journal:
    """Append-only JSON-lines journal at ``path`` (created on the first append)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def load(self) -> dict[str, JobRecord]:
        """Records by key (the last one of a key wins); repairs a torn last line."""
        if not self.path.exists():
            return {}
        data = self.path.read_bytes()
        records: dict[str, JobRecord] = {}
        *complete, tail = data.split(b"\n")  # tail: b"" after a final newline, else a torn line
        good_end = 0
        for number, raw in enumerate(complete, start=1):
            try:
                record = JobRecord.model_validate(json.loads(raw))
            except (ValueError, ValidationError) as exc:
                if number == len(complete) and not tail:
                    break  # the last line is broken: torn mid-write; its job runs again
                raise JournalError(f"{self.path}: line {number} is not a job record ({type(exc).__name__}); "
                                   "move the file away to start the experiment afresh") from None
            records[record.key] = record
            good_end += len(raw) + 1
        if good_end != len(data):
            with open(self.path, "r+b") as fh:
                fh.truncate(good_end)
                os.fsync(fh.fileno())
        return records

    def append(self, record: JobRecord) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        durable_append(self.path, record.to_line())

    def compact(self, records: Iterable[JobRecord]) -> None:
        """Replace the file, atomically, with exactly ``records`` in the given order."""
        write_bytes_atomic(self.path, b"".join(r.to_line() for r in records))
