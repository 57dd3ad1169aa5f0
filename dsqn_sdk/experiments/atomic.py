"""Small file-writing helpers of the experiment engine: an atomic replace (the project's one atomic writer,
:mod:`dsqn_sdk.atomic_write`), a durable append and a folder check."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..atomic_write import write_bytes_atomic


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader (or a crash) sees the old file or the new one, never half
    (:func:`dsqn_sdk.atomic_write.write_bytes_atomic`: temp file in the same folder, fsync, rename)."""
    write_bytes_atomic(path, data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """:func:`atomic_write_bytes` for UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def durable_append(path: str | os.PathLike[str], line: bytes) -> None:
    """Append one complete line with a single ``write`` on an O_APPEND descriptor, then fsync.

    A process killed during the call leaves at most a torn last line, which the journal reader ignores.
    """
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        view = memoryview(line)
        while view:
            written = os.write(fd, view)
            view = view[written:]
        os.fsync(fd)
    finally:
        os.close(fd)


def check_writable_folder(folder: str | os.PathLike[str]) -> Path:
    """Create ``folder`` if needed and prove it writable with a probe file; raise OSError naming it if not."""
    path = Path(folder)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"output folder {path} exists and is not a folder")
    path.mkdir(parents=True, exist_ok=True)
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-probe.", dir=path)
    except OSError as exc:
        raise PermissionError(f"output folder {path} is not writable: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)
    return path
