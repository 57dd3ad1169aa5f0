"""Writing files so that nothing is lost or clobbered: the one utility every writer of dsqn-sdk uses.

* The new content goes to a temporary file in the target's folder (same file system), is flushed
  and fsynced, then renamed over the target (atomic on POSIX), and the folder is fsynced. A crash,
  a kill or a full disk leaves the old file or the new one, never a partial one.
* On any failure (disk full, quota, ``ulimit -f``, an exception in the writer) the temporary file
  is removed and the old target is untouched. The error is an :class:`OSError` with one line.
* A process killed with ``kill -9`` cannot remove its temporary file; the name carries the
  writer's process id, and the next write into the same folder removes the temporary files of
  processes that no longer run (:func:`remove_stale_temps`).
* Temporary names are short (the target name is cut to 64 characters), so a target name up to the
  file system's limit (255 bytes) works.
* :func:`refuse_overwriting_inputs` refuses an output that resolves to one of the command's inputs.
* :func:`durable_append` appends one whole line and fsyncs it (the experiment journal), and
  :func:`check_writable_folder` creates an output folder and proves it writable before a long run.

It imports only the standard library.
"""

from __future__ import annotations

import errno
import io
import os
import re
import secrets
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

TEMP_SUFFIX = ".partial"
"""Suffix of every temporary file this module creates (``.<name>.<pid>.<random>.partial``)."""
_NAME_KEEP = 64
_TEMP_RE = re.compile(r"^\.(?P<stem>.*)\.(?P<pid>\d+)\.[0-9a-f]{8}" + re.escape(TEMP_SUFFIX) + "$")
_DISK_FULL = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT}


class OutputPathError(OSError):
    """An output path that must not be written (it is one of the inputs, a directory, ...)."""


def _folder(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def temp_path_for(target: str | os.PathLike[str]) -> Path:
    """A fresh temporary name next to ``target`` (not created)."""
    target = Path(target)
    return _folder(target) / f".{target.name[:_NAME_KEEP]}.{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}"


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temps(target: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files left next to ``target`` by writers that no longer run; return them."""
    target = Path(target)
    removed: list[Path] = []
    stem = target.name[:_NAME_KEEP]
    try:
        entries = list(os.scandir(_folder(target)))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP_RE.match(entry.name)
        if m is None or m.group("stem") != stem or _pid_alive(int(m.group("pid"))):
            continue
        try:
            os.unlink(entry.path)
            removed.append(Path(entry.path))
        except OSError:
            pass
    return removed


def _new_file_mode(target: Path) -> int:
    """Permission bits for the new file: those of the file it replaces, else 0o666 minus the umask."""
    try:
        return target.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _one_line(exc: OSError, target: Path) -> OSError:
    if exc.errno in _DISK_FULL:
        return OSError(exc.errno, f"{os.strerror(exc.errno)} (disk full or over a size limit); "
                       f"nothing written, {target} is unchanged")
    return exc


def check_output_path(target: str | os.PathLike[str]) -> Path:
    """Raise :class:`OutputPathError` when ``target`` cannot be a file this process writes."""
    target = Path(target)
    if target.is_dir():
        raise OutputPathError(f"output {target} is a directory")
    if target.exists() and not target.is_file():
        raise OutputPathError(f"output {target} exists and is not a regular file (a FIFO or device?)")
    if not _folder(target).is_dir():
        raise OutputPathError(f"output folder {_folder(target)} does not exist")
    return target


@contextmanager
def atomic_path(target: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path to write; renamed over ``target`` when the block ends without an exception.

    For writers that need a file name (HDF5 streaming). The temporary file is removed on every
    failure, and ``target`` keeps its old content.
    """
    target = check_output_path(target)
    remove_stale_temps(target)
    tmp = temp_path_for(target)
    try:
        yield tmp
        if not tmp.exists():
            raise OSError(f"the writer created no file for {target}")
        os.chmod(tmp, _new_file_mode(target))
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _one_line(exc, target) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_folder(_folder(target))


def write_bytes_atomic(target: str | os.PathLike[str], data: bytes | bytearray | memoryview,
                       verify: Callable[[Path], object] | None = None) -> Path:
    """Write ``data`` to ``target`` atomically (see the module's description); return the target.

    ``verify(temp_path)``, when given, runs on the complete temporary file before the rename; if it
    raises, nothing is replaced and the exception propagates.
    """
    target = Path(target)
    with atomic_path(target) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
        finally:
            os.close(fd)
        if verify is not None:
            verify(tmp)
    return target


def write_text_atomic(target: str | os.PathLike[str], text: str) -> Path:
    """:func:`write_bytes_atomic` for UTF-8 text; return the target."""
    return write_bytes_atomic(target, text.encode("utf-8"))


def write_via_buffer(target: str | os.PathLike[str], write: Callable[[io.BytesIO], object]) -> Path:
    """Let ``write`` fill an in-memory buffer, then write it atomically: a writer library never sees the disk
    fail (a full disk is one clean :class:`OSError`, never a crash inside the library)."""
    buffer = io.BytesIO()
    write(buffer)
    return write_bytes_atomic(target, buffer.getbuffer())


def _identity(path: str | os.PathLike[str]) -> tuple[int, int] | Path:
    p = Path(path)
    try:
        st = p.stat()
        return (st.st_dev, st.st_ino)
    except OSError:
        return p.resolve()


def refuse_overwriting_inputs(outputs: Iterable[tuple[str, str | os.PathLike[str]]],
                              inputs: Iterable[tuple[str, str | os.PathLike[str] | None]]) -> None:
    """Raise :class:`OutputPathError` when an output resolves to an input or to another output.

    ``outputs`` and ``inputs`` are (role, path) pairs; the message names both roles.
    """
    seen: dict[object, str] = {}
    for role, path in inputs:
        if path is not None:
            seen.setdefault(_identity(path), f"{role} {path}")
    for role, path in outputs:
        key = _identity(path)
        if key in seen:
            raise OutputPathError(f"{role} {path} is the same file as the {seen[key]}; it would be overwritten "
                                  "(choose another output path)")
        seen[key] = f"{role} {path}"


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
