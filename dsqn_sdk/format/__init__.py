"""The .qsnn v1 format core: models, reader, writer, checks. Imports no backend, torch or gymnasium."""

from .check import check_file
from .content_hash import content_sha256
from .errors import ERROR_CODES, FormatIssue, QSNNFormatError
from .io import read_qsnn, write_qsnn
from .isolation import read_qsnn_isolated
from .model import (
    FORMAT_VERSION,
    SUPPORTED_MAJOR,
    Decoding,
    Encoding,
    Layer,
    LayerMeta,
    Metadata,
    Provenance,
    QSNNModel,
    Quantization,
    RootMeta,
    Task,
    Timing,
    TuningRecord,
    utc_now,
)
from .safety import MODEL_FILE_KINDS, model_file_kind

__all__ = [
    "ERROR_CODES", "FORMAT_VERSION", "MODEL_FILE_KINDS", "SUPPORTED_MAJOR", "Decoding", "Encoding", "FormatIssue",
    "Layer", "LayerMeta", "Metadata", "Provenance", "QSNNFormatError", "QSNNModel", "Quantization", "RootMeta",
    "Task", "Timing", "TuningRecord", "check_file", "content_sha256", "model_file_kind", "read_qsnn",
    "read_qsnn_isolated", "utc_now", "write_qsnn",
]
