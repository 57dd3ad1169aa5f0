"""Read an untrusted .qsnn file in a child process with a CPU-time, wall-time and memory budget.

The container scan bounds everything the metadata declares, but some data has
no size in the metadata (the heap behind variable-length strings), and a
corrupt file can make the HDF5 C library loop forever or crash. Such a call
cannot be interrupted in-process. :func:`read_qsnn_isolated` therefore runs
:func:`~dsqn_sdk.format.read_qsnn` in a child Python with

* a CPU-time limit (``RLIMIT_CPU``) and a wall-clock limit,
* an address-space limit (``RLIMIT_AS``) of :data:`READ_MEMORY_BYTES` above the
  interpreter's own footprint,
* a file-size limit of 0 (the child writes no file) and no core dumps,
* a safe import path (``python -P``): nothing is imported from the working
  directory.

A budget overrun is ``QSNN-E031``; a crash of the C library is ``QSNN-E002``.
The child sends the model back pickled; the parent unpickles it with an
allow-list of the classes a model is made of.
"""

from __future__ import annotations

import io
import os
import pickle
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .errors import FormatIssue, QSNNFormatError

READ_CPU_SECONDS = 3
"""CPU seconds the child may use; the largest file the caps allow reads in well under one."""
READ_WALL_SECONDS = 60.0
"""Wall-clock seconds before the child is killed (a loaded machine slows it; the CPU limit catches loops)."""
READ_MEMORY_BYTES = 384 * 1024 * 1024
"""Address space the child may add to its start-up footprint (the caps bound a valid file to 64 MiB of data)."""
_ALLOWED_MODULES = ("builtins", "collections", "copyreg", "datetime", "numpy", "pydantic", "pydantic_core",
                    "dsqn_sdk.format", "_codecs", "typing")
_TIME_SIGNALS = {signal.SIGXCPU, signal.SIGKILL}


def safe_python() -> list[str]:
    """The command prefix of a child Python that imports nothing from the working directory."""
    return [sys.executable, "-P"]


def safe_child_env(**extra: str) -> dict[str, str]:
    """The environment for a child Python: this one, with a safe import path and one BLAS thread."""
    env = dict(os.environ, PYTHONSAFEPATH="1", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    env.update(extra)
    return env


@contextmanager
def safe_worker_path() -> Iterator[None]:
    """Worker processes started inside this block (``multiprocessing`` spawn) import nothing from the working
    directory.

    A spawned worker is ``python -c ...``, which would put the working directory first on ``sys.path``
    before it unpickles its task (so a ``pickle.py`` there would run). ``PYTHONSAFEPATH=1`` stops that,
    and the parent's own path is handed over without an empty entry or the working directory.
    """
    saved_env = os.environ.get("PYTHONSAFEPATH")
    saved_path = list(sys.path)
    cwd = os.getcwd()
    os.environ["PYTHONSAFEPATH"] = "1"
    sys.path[:] = [p for p in sys.path if p not in ("", ".", cwd)]
    try:
        yield
    finally:
        sys.path[:] = saved_path
        if saved_env is None:
            os.environ.pop("PYTHONSAFEPATH", None)
        else:
            os.environ["PYTHONSAFEPATH"] = saved_env


class _ModelUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module.split(".")[0] in _ALLOWED_MODULES or module.startswith("dsqn_sdk.format")
                or (module, name) == ("h5py._hl.base", "Empty")):  # an attribute with a null dataspace
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"unexpected class {module}.{name} from the reading process")


def _budget_issue(what: str) -> FormatIssue:
    return FormatIssue("QSNN-E031", "/", what,
                       "the file is corrupt or hostile (it declares more work than a .qsnn model needs); "
                       "rewrite it from its source")


def run_isolated_read(path: str | os.PathLike[str], *, verify_hash: bool = True, check_only: bool = False,
                      cpu_s: float = READ_CPU_SECONDS, wall_s: float = READ_WALL_SECONDS,
                      memory_bytes: int = READ_MEMORY_BYTES) -> tuple[Any, list[FormatIssue]]:
    """(model or None, issues) of reading ``path`` in a limited child process."""
    cmd = [*safe_python(), "-m", "dsqn_sdk.format._child", "check" if check_only else "read", os.fspath(path),
           str(int(max(1, cpu_s))), str(int(memory_bytes))]
    if not verify_hash:
        cmd.append("--no-hash")
    try:
        proc = subprocess.run(cmd, capture_output=True, timeout=wall_s, env=safe_child_env(),
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return None, [_budget_issue(f"reading did not finish within {wall_s:g} s (the HDF5 library can loop "
                                    "forever on some corrupt files)")]
    if -proc.returncode in _TIME_SIGNALS:
        return None, [_budget_issue(f"reading used more than {cpu_s:g} s of CPU time (the HDF5 library can loop "
                                    "forever on some corrupt files)")]
    if proc.returncode < 0:
        return None, [FormatIssue("QSNN-E002", "/", f"the HDF5 library crashed reading the file (signal "
                                  f"{-proc.returncode})", "the file is corrupt; rewrite it from its source")]
    try:
        kind, payload = _ModelUnpickler(io.BytesIO(proc.stdout)).load()
    except Exception:  # noqa: BLE001 - no result at all is reported the same way whatever the cause
        tail = proc.stderr.decode("utf-8", "replace").strip()[-200:]
        if "MemoryError" in tail or "out of memory" in tail.lower():
            return None, [_budget_issue(f"reading needed more than {memory_bytes // 2**20} MiB of memory")]
        return None, [FormatIssue("QSNN-E002", "/", "internal reader error: the reading process gave no result "
                                  f"(exit {proc.returncode}): {' '.join(tail.split())}",
                                  "please report this message to dsqn-sdk")]
    if kind == "model":
        return payload, []
    return None, [FormatIssue(**d) for d in payload]


def read_qsnn_isolated(path: str | os.PathLike[str], *, verify_hash: bool = True,
                       cpu_s: float = READ_CPU_SECONDS, wall_s: float = READ_WALL_SECONDS,
                       memory_bytes: int = READ_MEMORY_BYTES):
    """:func:`~dsqn_sdk.format.read_qsnn` in a child process with a time and memory budget.

    Returns the model, or raises :class:`~dsqn_sdk.format.QSNNFormatError` like ``read_qsnn``, plus
    ``QSNN-E031`` for a time or memory budget overrun and ``QSNN-E002`` for a crash of the HDF5 library.
    Use it for every file from an untrusted source; the CLI does.
    """
    model, issues = run_isolated_read(path, verify_hash=verify_hash, cpu_s=cpu_s, wall_s=wall_s,
                                      memory_bytes=memory_bytes)
    if issues:
        raise QSNNFormatError(issues, os.fspath(path))
    return model


# ----------------------------------------------------------------------------- child side
def _vm_size_bytes() -> int:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _limit_self(cpu_s: int, memory_bytes: int) -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_CPU, (cpu_s, cpu_s + 1))
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    base = _vm_size_bytes()
    if base:
        resource.setrlimit(resource.RLIMIT_AS, (base + memory_bytes, base + memory_bytes))


def child_main(argv: list[str]) -> int:
    """The child's side: limit this process, read, print the pickled (kind, payload) on stdout."""
    flags = [a for a in argv if a.startswith("--")]
    mode, path, cpu_s, memory_bytes = [a for a in argv if not a.startswith("--")]
    from .io import read_qsnn  # imported before the limits: trusted code, counted in the base footprint

    _limit_self(int(cpu_s), int(memory_bytes))
    try:
        model = read_qsnn(path, verify_hash="--no-hash" not in flags)
        result: tuple[str, Any] = ("model", None if mode == "check" else model)
    except QSNNFormatError as exc:
        result = ("issues", [i.to_dict() for i in exc.issues])
    except MemoryError:
        result = ("issues", [_budget_issue(f"reading needed more than {int(memory_bytes) // 2**20} MiB of "
                                           "memory").to_dict()])
    sys.stdout.buffer.write(pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL))
    sys.stdout.flush()
    return 0

