"""dsqn-sdk: quantised spiking Q-networks in the .qsnn format, on pluggable backends.

Importing this package imports no backend, torch or gymnasium.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from .backend import (
    Backend,
    BackendError,
    BackendOptionError,
    BackendUnavailable,
    Capabilities,
    InferResult,
    UnsupportedModel,
)
from .decoding import decode_action
from .encoding import Encoder
from .energy import EnergyEstimate
from .format import FORMAT_VERSION, QSNNFormatError, QSNNModel, read_qsnn, write_qsnn
from .registry import get_backend, list_backends

try:
    __version__ = version("dsqn-sdk")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"

__all__ = [
    "FORMAT_VERSION", "Backend", "BackendError", "BackendOptionError", "BackendUnavailable", "Capabilities", "Encoder",
    "EnergyEstimate", "InferResult", "QSNNFormatError", "QSNNModel", "UnsupportedModel", "__version__",
    "decode_action", "get_backend", "list_backends", "read_qsnn", "write_qsnn",
]
