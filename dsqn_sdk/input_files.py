"""Checks on an input file before it is opened or loaded: the file kind, its size, what a zip unpacks to,
and that loaded tensors are what their storages hold. Torch-free (torch objects are only inspected).

Each check raises :class:`UnsafeInputError` (a ``ValueError``) with one line naming the file.
"""

from __future__ import annotations

import hashlib
import os
import stat
import zipfile
from pathlib import Path
from typing import Any

from .format.safety import MAX_ELEMENTS_PER_DATASET, ZIP_SIGNATURE

MAX_SOURCE_BYTES = 256 * 1024 * 1024
"""Cap on a checkpoint file, and on the unpacked size of the members of a zip checkpoint."""
MAX_TENSOR_ELEMENTS = MAX_ELEMENTS_PER_DATASET
"""Cap on the elements of one tensor (the .qsnn per-dataset cap: a 4096 x 4096 layer)."""
SUPPORTED_TORCH_DTYPES = ("float64", "float32", "float16", "int64", "int32", "int16", "int8", "uint8", "bool")
"""Tensor dtypes a checkpoint may hold; others (bfloat16, float8, complex, quantised) are refused."""


class UnsafeInputError(ValueError):
    """An input file that is not read: not a regular file, too large, or holding more than it declares."""


def regular_file(path: str | Path, what: str, limit: int = MAX_SOURCE_BYTES) -> Path:
    """``path`` if it is a regular file of at most ``limit`` bytes; else UnsafeInputError (nothing is opened).

    A FIFO would block the reader forever and a device could be endless, so both are refused from
    ``stat`` alone, before any ``open``.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        raise UnsafeInputError(f"{what} {path}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise UnsafeInputError(f"{what} {path} is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise UnsafeInputError(f"{what} {path} is not a regular file (a FIFO, socket or device is never read)")
    if st.st_size > limit:
        raise UnsafeInputError(f"{what} {path} is {st.st_size} bytes, over the cap of {limit}")
    return path


def check_zip_members(path: str | Path) -> None:
    """The members of a zip checkpoint, sized from the zip directory before anything is unpacked."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise UnsafeInputError(f"{path} is not a readable torch checkpoint: {exc}") from None
    if len(infos) > 100_000:
        raise UnsafeInputError(f"{path} holds {len(infos)} zip members, over the cap of 100000")
    unpacked = sum(i.file_size for i in infos)
    if unpacked > MAX_SOURCE_BYTES:
        raise UnsafeInputError(f"{path} unpacks to {unpacked} bytes, over the cap of {MAX_SOURCE_BYTES} (a zip bomb?)")


def check_tensor(name: str, v: Any) -> None:
    """Refuse a tensor of an unsupported dtype, over the size cap, or larger than its storage (zero stride)."""
    dtype = str(v.dtype).removeprefix("torch.")
    if dtype not in SUPPORTED_TORCH_DTYPES:
        raise UnsafeInputError(f"tensor '{name}' has dtype {dtype}; supported: {', '.join(SUPPORTED_TORCH_DTYPES)} "
                              "(convert it with tensor.float() before saving)")
    if v.numel() > MAX_TENSOR_ELEMENTS:
        raise UnsafeInputError(f"tensor '{name}' has {v.numel()} elements, over the cap of {MAX_TENSOR_ELEMENTS}")
    if v.numel() and v.untyped_storage().nbytes() < v.numel() * v.element_size():
        raise UnsafeInputError(f"tensor '{name}' of shape {tuple(v.shape)} is larger than the storage it views "
                              "(zero or overlapping strides); save a contiguous tensor")


def check_tensors(obj: Any, where: str, depth: int = 0) -> None:
    """:func:`check_tensor` on every tensor in a loaded payload (dicts and lists, up to 32 levels deep)."""
    import torch

    if depth > 32:
        raise UnsafeInputError(f"{where}: nested deeper than 32 levels")
    if isinstance(obj, torch.Tensor):
        check_tensor(where, obj)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            check_tensors(v, f"{where}.{k}" if where else str(k), depth + 1)
    elif isinstance(obj, (list, tuple)):
        for k, v in enumerate(obj):
            check_tensors(v, f"{where}[{k}]", depth + 1)


def torch_container_problem(path: str | Path) -> str | None:
    """Why the regular file ``path`` cannot hold a torch checkpoint, from its first bytes and its zip
    directory alone: it is empty, or it starts as a zip archive (a torch checkpoint's container) whose
    directory cannot be read (cut short or damaged); None otherwise."""
    with open(path, "rb") as fh:
        head = fh.read(len(ZIP_SIGNATURE))
    if not head:
        return "is empty"
    if head == ZIP_SIGNATURE and not zipfile.is_zipfile(path):
        return ("starts as a zip archive, the container of a torch checkpoint, but its zip directory cannot be "
                "read: the file is cut short or damaged")
    return None


def safe_torch_load(path: str | Path, what: str) -> Any:
    """``torch.load(weights_only=True)`` after the file-kind, size and zip checks, then :func:`check_tensors`.

    Every failure is :class:`UnsafeInputError` with one line (torch raises many types for damaged files).
    """
    import pickle
    import struct

    import torch

    path = regular_file(path, what)
    problem = torch_container_problem(path)
    if problem is not None:
        raise UnsafeInputError(f"{what} {path} {problem}")
    if zipfile.is_zipfile(path):
        check_zip_members(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError, MemoryError, RecursionError,
            KeyError, TypeError, AttributeError, IndexError, struct.error, zipfile.BadZipFile) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise UnsafeInputError(f"{what} {path} cannot be read as a torch checkpoint: {type(exc).__name__}: "
                               f"{first[:200]}") from None
    check_tensors(payload, "")
    return payload


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's bytes, read in 1 MiB blocks (a checkpoint's or a model's identity)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
