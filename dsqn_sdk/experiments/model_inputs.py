"""A model file as the input of engine jobs: the model read once, its path, and the SHA-256 of its bytes.

A job names its model by the hash of the file's bytes (in its hashed params, so the journal key
changes when the file does) and by its path (an unhashed input: where a worker process reads it).
The process that starts an experiment reads the model once (:func:`open_model_file`); while
:func:`held_in_memory` holds it, a job that runs in this process takes the model from memory by that
hash (:func:`job_model`) instead of reading the file again. A worker process reads the file and
checks the hash first.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from ..format import QSNNModel, read_qsnn
from ..input_files import file_sha256


@dataclass(frozen=True)
class ModelFile:
    """A model as read from ``path``, whose bytes hash to ``sha256``."""

    model: QSNNModel
    path: str
    sha256: str


def open_model_file(model: str | os.PathLike[str]) -> ModelFile:
    """Read a .qsnn path or a shipped name once (in the isolated reader, as every untrusted file) and hash it."""
    from ..runner import resolve_model

    qmodel, path = resolve_model(model)
    return ModelFile(qmodel, str(path), file_sha256(path))


_HELD: dict[str, QSNNModel] = {}
"""models of the experiments running in this process, by the SHA-256 of their file"""


@contextmanager
def held_in_memory(source: ModelFile) -> Iterator[ModelFile]:
    """While inside, :func:`job_model` in this process answers ``source.sha256`` with ``source.model``."""
    before = _HELD.get(source.sha256)
    _HELD[source.sha256] = source.model
    try:
        yield source
    finally:
        if before is None:
            _HELD.pop(source.sha256, None)
        else:
            _HELD[source.sha256] = before


def job_model(path: str, sha256: str, changed: type[Exception], what: str) -> QSNNModel:
    """The model a job names: from memory when this process holds it, else read from ``path`` after
    checking its hash (``changed(...)``, naming the ``what`` that started, if the file differs)."""
    held = _HELD.get(sha256)
    if held is not None:
        return held
    if file_sha256(path) != sha256:
        raise changed(f"{path} changed since the {what} started (its SHA-256 differs)")
    return read_qsnn(path)
