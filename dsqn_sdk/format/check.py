"""`check_file`: every problem of a .qsnn file, as a list (the library side of `qsnn check`)."""

from __future__ import annotations

import os

from .errors import FormatIssue, QSNNFormatError
from .io import read_qsnn


def check_file(path: str | os.PathLike[str], *, verify_hash: bool = True) -> list[FormatIssue]:
    """Return every problem found in ``path``; an empty list means the file is valid.

    Checking runs in stages: path and signature, container safety scan,
    metadata and arrays, consistency (then the content hash). Each stage
    reports all of its problems; a later stage runs only when the earlier
    ones passed, because it cannot safely read a file that failed them.
    """
    try:
        read_qsnn(path, verify_hash=verify_hash)
    except QSNNFormatError as exc:
        return list(exc.issues)
    return []
