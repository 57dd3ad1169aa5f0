"""The float network every converter input is brought to before quantisation.

A :class:`FloatNetwork` is a framework-neutral description of a trained
dense spiking Q-network in the float (trained) domain: weights, biases,
thresholds, decays and resets per layer, plus the timing, encoding and task
fields a .qsnn file needs. Checkpoint loaders and the NIR importer produce
one; :func:`dsqn_converters.quantize.quantize_network` turns it into a
:class:`~dsqn_sdk.format.QSNNModel`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class ConversionError(ValueError):
    """The input cannot be converted; the message names the file or layer at fault."""

    def __init__(self, message: str, *, layer: str | None = None):
        self.layer = layer
        super().__init__(f"layer {layer}: {message}" if layer else message)


@dataclass
class FloatLayer:
    """One dense LIF layer in the float domain (weight orientation (n_out, n_in), as nn.Linear)."""

    name: str
    weight: np.ndarray
    threshold: np.ndarray
    """() or (n_out,); unused for the non-spiking readout"""
    beta: np.ndarray
    """() or (n_out,)"""
    reset: str
    spiking: bool
    bias: np.ndarray | None = None

    @property
    def n_in(self) -> int:
        return int(self.weight.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.weight.shape[0])


@dataclass
class FloatNetwork:
    """A whole float DSQN plus the fields a .qsnn file records besides the arrays."""

    layers: list[FloatLayer]
    env_id: str
    feature_scale: np.ndarray
    T_sim: int = 10
    tick_s: float = 1e-3
    timing_mode: str = "snntorch"
    reset_delay: bool = True
    generator: str = "regular"
    clip_max: float = 1.0
    action_labels: list[str] | None = None
    source_file: str | None = None
    source_sha256: str | None = None
    fine_tuned_for: dict | None = None
    """conversion settings {lam, max_mode, rounding} the weights were fine-tuned for (quantisation-aware), if any"""
    notes: list[str] = field(default_factory=list)
    """conversion notes carried to the report (assumptions, dropped fields)"""

    @property
    def layer_sizes(self) -> list[int]:
        return [self.layers[0].n_in] + [layer.n_out for layer in self.layers]

    def check(self) -> None:
        """Raise :class:`ConversionError` naming the first layer whose arrays cannot be quantised."""
        if len(self.layers) < 1:
            raise ConversionError("the network has no layers")
        for k, layer in enumerate(self.layers):
            w = np.asarray(layer.weight)
            if w.ndim != 2:
                raise ConversionError(f"weight must be 2-D (n_out, n_in), found shape {w.shape}", layer=layer.name)
            if k > 0 and w.shape[1] != self.layers[k - 1].n_out:
                raise ConversionError(
                    f"takes {w.shape[1]} inputs but layer {self.layers[k - 1].name} has "
                    f"{self.layers[k - 1].n_out} outputs (mismatched layer sizes)", layer=layer.name)
            if not np.all(np.isfinite(w)):
                bad = int(np.size(w) - np.count_nonzero(np.isfinite(w)))
                raise ConversionError(f"weight holds {bad} NaN/inf value(s)", layer=layer.name)
            if layer.bias is not None:
                b = np.asarray(layer.bias)
                if b.shape != (w.shape[0],):
                    raise ConversionError(f"bias has shape {b.shape}, expected ({w.shape[0]},)", layer=layer.name)
                if not np.all(np.isfinite(b)):
                    raise ConversionError("bias holds NaN/inf values", layer=layer.name)
            for pname in ("threshold", "beta"):
                arr = np.asarray(getattr(layer, pname), dtype=np.float64)
                if arr.shape not in ((), (w.shape[0],)):
                    raise ConversionError(f"{pname} has shape {arr.shape}, expected () or ({w.shape[0]},)",
                                          layer=layer.name)
                if not np.all(np.isfinite(arr)):
                    raise ConversionError(f"{pname} is not finite", layer=layer.name)
            if layer.spiking and np.any(np.asarray(layer.threshold) <= 0):
                raise ConversionError("threshold must be > 0 on a spiking layer", layer=layer.name)
            beta = np.asarray(layer.beta)
            if np.any(beta < 0) or np.any(beta > 1):
                raise ConversionError("beta must lie in [0, 1]", layer=layer.name)
            if layer.spiking == (k == len(self.layers) - 1):
                raise ConversionError("only the last layer is the non-spiking readout", layer=layer.name)
        fs = np.asarray(self.feature_scale, dtype=np.float64)
        if fs.ndim != 1 or 2 * fs.shape[0] != self.layers[0].n_in:
            raise ConversionError(
                f"feature_scale has {fs.size} entries but the first layer takes {self.layers[0].n_in} inputs; "
                f"the signed two-neuron split needs inputs = 2 x observation size")
        if not np.all(np.isfinite(fs)) or np.any(fs <= 0):
            raise ConversionError("feature_scale entries must be finite and > 0")
        if self.T_sim < 1:
            raise ConversionError(f"T_sim must be >= 1, got {self.T_sim}")
