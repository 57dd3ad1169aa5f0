"""The float DSQN as snnTorch modules, its config, and the ``model.pt`` checkpoint.

Shared by ``qsnn train`` (which trains it) and ``qsnn convert`` (which
quantises it). A plain snnTorch user's network of ``nn.Linear`` + ``snn.Leaky``
layers has the same state_dict shape and converts the same way.

Forward pass per environment step, with all state zeroed first:
for t in 0..T-1: x_t = raster[:, t]; for each layer k: I = fc_k(x); s, mem_k = lif_k(I, mem_k); x = s.
The readout ``Leaky`` (beta_out, reset 'none') never spikes; Q = its membrane at t = T-1.
The equations: :mod:`dsqn_sdk.neurons` (timing mode ``snntorch``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import snntorch as snn
import torch
import torch.nn as nn
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field

from .format.model import Generator
from .neurons import HiddenResetKind, TimingMode

CHECKPOINT_FORMAT = "dsqn-checkpoint"
CHECKPOINT_VERSION = 1


class DSQNConfig(BaseModel):
    """Everything needed to rebuild and encode for a DSQN (stored in model.pt)."""

    model_config = ConfigDict(extra="forbid")

    env_id: str
    layer_sizes: list[int] = Field(description="[inputs, hidden..., actions]; inputs = 2 x observation size")
    T_sim: int = 10
    beta: float = 0.8
    threshold: float = 0.5
    reset: HiddenResetKind = "subtract"
    reset_delay: bool = True
    beta_out: float = 1.0
    bias: bool = False
    generator: Generator = "regular"
    feature_scale: list[float] = Field(description="per observation feature, divides before clipping")
    clip_max: float = 1.0
    timing_mode: TimingMode = "snntorch"
    tick_s: float = 1e-3
    action_labels: list[str] | None = None


class DSQN(nn.Module):
    """Deep spiking Q-network of ``nn.Linear`` + ``snn.Leaky`` layers."""

    def __init__(self, cfg: DSQNConfig, spike_grad: Any = None):
        super().__init__()
        self.cfg = cfg
        sizes = cfg.layer_sizes
        self.fcs = nn.ModuleList(nn.Linear(a, b, bias=cfg.bias) for a, b in zip(sizes[:-1], sizes[1:]))
        lifs: list[nn.Module] = [
            snn.Leaky(beta=cfg.beta, threshold=cfg.threshold, reset_mechanism=cfg.reset,
                      reset_delay=cfg.reset_delay, spike_grad=spike_grad)
            for _ in sizes[1:-1]
        ]
        lifs.append(snn.Leaky(beta=cfg.beta_out, threshold=1.0, reset_mechanism="none"))
        self.lifs = nn.ModuleList(lifs)
        self.weight_transform: Callable[[list[torch.Tensor]], list[torch.Tensor]] | None = None
        """maps the stored weights to the ones the forward pass uses (quantisation-aware fine-tuning)"""

    def effective_weights(self) -> list[torch.Tensor]:
        """The weight of each layer as the forward pass uses it: stored, or through ``weight_transform``."""
        stored = [fc.weight for fc in self.fcs]
        return stored if self.weight_transform is None else self.weight_transform(stored)

    def forward(self, raster: torch.Tensor, record: bool = False) -> torch.Tensor | tuple[torch.Tensor, dict]:
        """raster (B, T, n_in) -> Q (B, n_actions); with ``record``, also per-layer spikes and the trace."""
        B, T, _ = raster.shape
        mems = [torch.zeros(B, fc.out_features, dtype=raster.dtype, device=raster.device) for fc in self.fcs]
        spikes: list[list[torch.Tensor]] = [[] for _ in self.fcs[:-1]]
        trace = []
        last = len(self.fcs) - 1
        weights = self.effective_weights()
        for t in range(T):
            x = raster[:, t]
            for k, (fc, lif) in enumerate(zip(self.fcs, self.lifs)):
                spk, mems[k] = lif(F.linear(x, weights[k], fc.bias), mems[k])
                if k < last:
                    x = spk
                    if record:
                        spikes[k].append(spk.detach())
            if record:
                trace.append(mems[last].detach())
        q = mems[last]
        if record:
            return q, {"spikes": [torch.stack(s, 1) for s in spikes], "output_trace": torch.stack(trace, 1)}
        return q


def deployable_state_dict(model: DSQN) -> dict[str, torch.Tensor]:
    """The state_dict with each weight as the forward pass uses it (what a converter must see)."""
    sd = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    for k, w in enumerate(model.effective_weights()):
        sd[f"fcs.{k}.weight"] = w.detach().cpu().clone()
    return sd


def save_checkpoint(path: str, model: DSQN, extra: dict[str, Any] | None = None) -> None:
    """Write a checkpoint that loads with ``torch.load(weights_only=True)``."""
    payload: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "config": model.cfg.model_dump(),
        "state_dict": deployable_state_dict(model),
    }
    if extra:
        payload.update(extra)
    torch.save(payload, path)


def load_checkpoint(path: str) -> tuple[DSQN, dict[str, Any]]:
    """Load a ``qsnn train`` checkpoint safely (weights_only) and rebuild the network."""
    from pydantic import ValidationError

    from .format.errors import validation_summary
    from .input_files import safe_torch_load

    payload = safe_torch_load(path, "checkpoint")
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a {CHECKPOINT_FORMAT} file")
    try:
        cfg = DSQNConfig.model_validate(payload.get("config"))
        net = DSQN(cfg)
        net.load_state_dict(payload["state_dict"])
    except ValidationError as exc:
        raise ValueError(f"{path}: config: {validation_summary(exc)}") from None
    except (KeyError, TypeError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path}: the state_dict does not fit its config: {first[:200]}") from None
    return net, payload
