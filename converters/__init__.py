"""Converters into the .qsnn format: snnTorch checkpoints (quantisation) and NIR graphs.

Importing this package imports neither torch nor nir; the loaders do, when called.
"""

from .convert import ConversionReport, convert_checkpoint, convert_network
from .float_network import ConversionError, FloatLayer, FloatNetwork
from .quantize import LayerQuantStats, parse_lambda, quantize_matrix, quantize_network
from .snntorch_checkpoint import Architecture, load_architecture, load_float_network

__all__ = [
    "Architecture", "ConversionError", "ConversionReport", "FloatLayer", "FloatNetwork", "LayerQuantStats",
    "convert_checkpoint", "convert_network", "load_architecture", "load_float_network", "parse_lambda",
    "quantize_matrix", "quantize_network",
]
