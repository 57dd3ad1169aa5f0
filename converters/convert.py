"""``convert_checkpoint``: an snnTorch checkpoint file -> (QSNNModel, ConversionReport)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dsqn_sdk.format.model import QSNNModel

from .float_network import FloatNetwork
from .quantize import LayerQuantStats, matches_fine_tuning, quantize_network
from .snntorch_checkpoint import Architecture, load_float_network


@dataclass
class ConversionReport:
    """What a conversion did: settings, per-layer statistics, warnings, notes, fidelity."""

    source: str
    settings: dict[str, Any]
    layers: list[LayerQuantStats]
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    fidelity: dict[str, Any] | None = None
    output: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "output": self.output, "settings": self.settings,
                "layers": [s.to_dict() for s in self.layers], "warnings": list(self.warnings),
                "notes": list(self.notes), "fidelity": self.fidelity}


def convert_network(net: FloatNetwork, *, lam: str | float | Sequence[float] | None = None,
                    max_mode: str | None = None, rounding: str | None = None, timing_mode: str | None = None,
                    generator: str | None = None, source: str = "", model_name: str | None = None,
                    target: str | None = None) -> tuple[QSNNModel, ConversionReport]:
    """Quantise an already loaded float network and describe what happened (None: see ``quantize_network``).

    ``target`` 'spinnaker2' converts for that chip: weights clipped to [-127, 127] and, unless
    ``timing_mode`` says otherwise, spinnaker2 timing.
    """
    if target == "spinnaker2" and timing_mode is None:
        timing_mode = "spinnaker2"
    model, stats, warnings = quantize_network(net, lam=lam, max_mode=max_mode, rounding=rounding,
                                              timing_mode=timing_mode, generator=generator, model_name=model_name,
                                              target=target)
    quant = model.metadata.quantization
    settings = {"lambda": quant.lam, "max_mode": quant.max_mode, "rounding": quant.rounding,
                "weight_range": [quant.clip_min, quant.clip_max], "target": target,
                "timing_mode": model.metadata.timing.mode, "generator": model.metadata.encoding.generator,
                "T_sim": model.T_sim, "env_id": net.env_id, "layer_sizes": net.layer_sizes}
    if matches_fine_tuning(net, quant.lam, quant.max_mode):
        net.notes.append("the weights were fine-tuned quantisation-aware for these settings: they lie on the int8 "
                         "grid, so the float network and the file compute the same thing")
    if timing_mode and timing_mode != net.timing_mode:
        net.notes.append(f"timing mode changed from '{net.timing_mode}' (source) to '{timing_mode}'; the "
                         "thresholds are scaled, not re-tuned, for the new mode: check the fidelity report")
    return model, ConversionReport(source=source, settings=settings, layers=stats, warnings=warnings,
                                   notes=list(net.notes))


def convert_checkpoint(path: str | Path, *, arch: Architecture | None = None,
                       lam: str | float | Sequence[float] | None = None, max_mode: str | None = None,
                       rounding: str | None = None, timing_mode: str | None = None, generator: str | None = None,
                       trust_pickle: bool = False, model_name: str | None = None,
                       target: str | None = None) -> tuple[QSNNModel, ConversionReport, FloatNetwork]:
    """Load ``path`` safely, quantise it; returns (model, report, the float network it came from)."""
    net = load_float_network(path, arch=arch, trust_pickle=trust_pickle)
    model, report = convert_network(net, lam=lam, max_mode=max_mode, rounding=rounding, timing_mode=timing_mode,
                                    generator=generator, source=str(path), model_name=model_name, target=target)
    return model, report, net
