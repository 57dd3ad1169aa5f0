"""`check_file`: every problem of a .qsnn file, as a list (the library side of `qsnn check`).

With ``timeout_s`` the check runs in a child process (``python -m
dsqn_sdk.format.check``), so that a file which makes the HDF5 C library hang
or crash -- fuzzing found corrupt variable-length strings that make HDF5
2.0.0 loop forever -- yields a QSNN-E002 issue instead of a hung or dead
caller. ``qsnn check`` uses this by default.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from .errors import FormatIssue, QSNNFormatError
from .io import read_qsnn


def _check_in_process(path: str | os.PathLike[str], verify_hash: bool) -> list[FormatIssue]:
    try:
        read_qsnn(path, verify_hash=verify_hash)
    except QSNNFormatError as exc:
        return list(exc.issues)
    return []


def _check_in_child(path: str | os.PathLike[str], verify_hash: bool, timeout_s: float) -> list[FormatIssue]:
    cmd = [sys.executable, "-m", "dsqn_sdk.format.check", os.fspath(path)]
    if not verify_hash:
        cmd.append("--no-hash")
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return [FormatIssue("QSNN-E002", "/", f"reading did not finish within {timeout_s:g} s (the HDF5 library "
                            "can loop forever on some corrupt files)", "the file is corrupt; rewrite it from its source")]
    if proc.returncode < 0:
        return [FormatIssue("QSNN-E002", "/", f"the HDF5 library crashed reading the file (signal {-proc.returncode})",
                            "the file is corrupt; rewrite it from its source")]
    try:
        return [FormatIssue(**d) for d in json.loads(proc.stdout)["issues"]]
    except (ValueError, KeyError, TypeError):
        return [FormatIssue("QSNN-E002", "/", "internal reader error: the checking process gave no result "
                            f"(exit {proc.returncode}): {proc.stderr.strip()[-200:]}",
                            "please report this message to dsqn-sdk")]


def check_file(path: str | os.PathLike[str], *, verify_hash: bool = True,
               timeout_s: float | None = None) -> list[FormatIssue]:
    """Return every problem found in ``path``; an empty list means the file is valid.

    Checking runs in stages: path and signature, container safety scan,
    metadata and arrays, consistency (then the content hash). Each stage
    reports all of its problems; a later stage runs only when the earlier
    ones passed, because it cannot safely read a file that failed them.
    ``timeout_s`` (seconds) isolates the check in a child process.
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
