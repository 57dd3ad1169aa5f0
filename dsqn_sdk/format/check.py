"""`check_file`: every problem of a .qsnn file, as a list (the library side of `qsnn check`).

With ``timeout_s`` the check runs in a child process with a time and memory
budget (:mod:`dsqn_sdk.format.isolation`), so that a file which makes the HDF5
C library hang, crash or allocate without bound -- fuzzing found corrupt
variable-length strings that make HDF5 2.0.0 loop forever -- yields a
QSNN-E031 (budget) or QSNN-E002 (crash) issue instead of a hung or dead
caller. ``qsnn check`` uses this by default.
"""

from __future__ import annotations

import json
import os
import sys

from .errors import FormatIssue, QSNNFormatError
from .io import read_qsnn
from .isolation import READ_CPU_SECONDS, run_isolated_read


def _check_in_process(path: str | os.PathLike[str], verify_hash: bool) -> list[FormatIssue]:
    try:
        read_qsnn(path, verify_hash=verify_hash)
    except QSNNFormatError as exc:
        return list(exc.issues)
    return []


def _check_in_child(path: str | os.PathLike[str], verify_hash: bool, timeout_s: float) -> list[FormatIssue]:
    return run_isolated_read(path, verify_hash=verify_hash, check_only=True, wall_s=timeout_s,
                             cpu_s=min(READ_CPU_SECONDS, max(timeout_s, 1)))[1]


def check_file(path: str | os.PathLike[str], *, verify_hash: bool = True,
               timeout_s: float | None = None) -> list[FormatIssue]:
    """Return every problem found in ``path``; an empty list means the file is valid.

    Checking runs in stages: path and signature, container safety scan,
    metadata and arrays, consistency (then the content hash). Each stage
    reports all of its problems; a later stage runs only when the earlier
    ones passed, because it cannot safely read a file that failed them.
    ``timeout_s`` (wall seconds) isolates the check in a child process with a CPU-time limit of
    :data:`~dsqn_sdk.format.isolation.READ_CPU_SECONDS` (at most ``timeout_s``) and a memory limit.
    """
    if timeout_s is None:
        return _check_in_process(path, verify_hash)
    return _check_in_child(path, verify_hash, timeout_s)


def _main(argv: list[str]) -> int:
    """Child-process entry: print {"issues": [...]} as JSON; exit 0 valid, 1 invalid."""
    args = [a for a in argv if a != "--no-hash"]
    if len(args) != 1:
        print("usage: python -m dsqn_sdk.format.check FILE [--no-hash]", file=sys.stderr)
        return 2
    issues = _check_in_process(args[0], "--no-hash" not in argv)
    print(json.dumps({"issues": [i.to_dict() for i in issues]}))
    return 1 if issues else 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
