"""Quantisation-aware fine-tuning: the forward pass uses the weights ``qsnn convert`` will write.

With quantisation-aware training on, layer k's weight W is replaced in every forward pass by
``W_int / scale_k``, where ``scale_k`` and ``W_int`` come from the converter's own functions
(:func:`dsqn_converters.quantize.layer_scales` and :func:`~dsqn_converters.quantize.quantize_matrix`,
lambda = 1). The gradient passes straight through to the stored float weight (straight-through
estimator), so small updates accumulate until they move a weight to the next integer level.

Checkpoints store the grid weights ``W_int / scale_k`` (:func:`dsqn_sdk.torch_dsqn.deployable_state_dict`):
converting them with the same max mode and rounding gives back exactly ``W_int``, so the float network
and the converted file are the same network and the fidelity check measures only float32 arithmetic.
Only lambda = 1 is offered: with lambda > 1 the largest weights clip, the stored grid weights no
longer carry the scale, and a later conversion could not recover it.
"""

from __future__ import annotations

import numpy as np
import torch

from dsqn_converters.quantize import FINE_TUNED_FOR_KEY, QuantAwareSettings, layer_scales, quantize_matrix

__all__ = ["FINE_TUNED_FOR_KEY", "FakeQuantizer", "QuantAwareSettings"]


class FakeQuantizer:
    """``weight_transform`` of a :class:`~dsqn_sdk.torch_dsqn.DSQN`: weights -> their int8 grid values."""

    def __init__(self, settings: QuantAwareSettings):
        if settings.lam != 1.0:
            raise ValueError("quantisation-aware fine-tuning supports lambda = 1 only")
        self.settings = settings

    def grid_values(self, weights: list[torch.Tensor]) -> list[torch.Tensor]:
        """``W_int / scale`` per layer, exactly as the converter would quantise these weights."""
        arrays = [w.detach().cpu().to(torch.float64).numpy() for w in weights]
        scales, _ = layer_scales(arrays, [1.0] * len(arrays), self.settings.max_mode)
        out = []
        for w, a, s in zip(weights, arrays, scales):
            q, _, _ = quantize_matrix(a, s, self.settings.rounding)
            out.append(torch.from_numpy(q.astype(np.float64) / s).to(dtype=w.dtype, device=w.device))
        return out

    def __call__(self, weights: list[torch.Tensor]) -> list[torch.Tensor]:
        return [w + (g - w).detach() for w, g in zip(weights, self.grid_values(weights))]
