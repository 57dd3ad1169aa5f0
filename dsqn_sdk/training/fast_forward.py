"""A faster forward/backward pass for :class:`dsqn_sdk.torch_dsqn.DSQN`, same maths as its snnTorch modules.

The snnTorch modules step tick by tick: for t, for layer k, ``Linear`` then ``Leaky``.
A feed-forward network has no path from layer k+1 back to layer k within a tick, so the
same numbers come out layer by layer instead:

1. one matrix product gives layer k's input current for all T ticks at once;
2. the LIF recurrence of that layer runs over T in a custom autograd function (a compiled
   numba kernel, float32) whose backward pass is written out by hand (no autograd graph);
3. the non-spiking readout's last-tick membrane is a weighted sum over ticks,
   ``Q = sum_t beta_out^(T-1-t) (W s_t + b)``, i.e. one matrix product.

The recurrence is snnTorch ``Leaky`` with reset_delay True or False, the ``snntorch`` timing mode of
:mod:`dsqn_sdk.neurons` (the reset flag detached, as in snnTorch; without the delay the spike of the
immediate reset carries the surrogate gradient, as in snnTorch), with the ATan surrogate
``dS/dU = (alpha/2) / (1 + (pi alpha U / 2)^2)``, alpha = 2.
tests/test_training_fast_path.py checks outputs and gradients against the modules.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from ..torch_dsqn import DSQN
from .lif_kernels import lif_backward, lif_backward_no_delay, lif_forward, lif_forward_no_delay

ATAN_ALPHA = 2.0  # snnTorch's default surrogate (surrogate.atan(alpha=2))


class LinearLIF(torch.autograd.Function):
    """Spikes (T, B, N) of ``Linear`` + ``Leaky`` driven by inputs x (T*B, n_in), state starting at zero.

    The current of all T ticks is one matrix product; the LIF recurrence then runs in a
    compiled kernel (float32, snnTorch's operation order). The backward pass is the exact
    adjoint of that recurrence with the ATan surrogate, then the two matrix products for
    the input and weight gradients.
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, T: int,
                beta: float, threshold: float, zero_reset: bool, reset_delay: bool = True) -> torch.Tensor:
        if x.dtype != torch.float32:
            raise TypeError("the fast path computes in float32 (as snnTorch's spikes are float32)")
        mems = F.linear(x, weight, bias).reshape(T, -1).contiguous()
        spikes = torch.empty_like(mems)
        b, thr = np.float32(beta), np.float32(threshold)
        if reset_delay:
            resets = spikes  # the reset flag is the previous tick's spike
            lif_forward(mems.numpy(), spikes.numpy(), b, thr, zero_reset)
        else:
            resets = torch.empty_like(mems)
            lif_forward_no_delay(mems.numpy(), spikes.numpy(), resets.numpy(), b, thr, zero_reset)
        ctx.save_for_backward(x, weight, mems, spikes, resets)
        ctx.has_bias = bias is not None
        ctx.beta, ctx.threshold, ctx.zero_reset, ctx.reset_delay = beta, threshold, zero_reset, reset_delay
        return spikes.reshape(T, -1, weight.shape[0])

    @staticmethod
    def backward(ctx, grad_spikes: torch.Tensor):
        x, weight, mems, spikes, resets = ctx.saved_tensors
        grad = torch.empty_like(mems)
        grad_s = grad_spikes.reshape(mems.shape).contiguous().numpy()
        surrogate = (np.float32(ctx.beta), np.float32(ctx.threshold), np.float32(math.pi / 2 * ATAN_ALPHA),
                     np.float32(ATAN_ALPHA / 2), ctx.zero_reset)
        if ctx.reset_delay:
            lif_backward(mems.numpy(), spikes.numpy(), grad_s, grad.numpy(), *surrogate)
        else:
            lif_backward_no_delay(mems.numpy(), spikes.numpy(), resets.numpy(), grad_s, grad.numpy(), *surrogate)
        g = grad.reshape(-1, weight.shape[0])  # dL/dI for every (t, b)
        grad_x = g @ weight if ctx.needs_input_grad[0] else None
        grad_w = g.t() @ x if ctx.needs_input_grad[1] else None
        grad_b = g.sum(0) if ctx.has_bias and ctx.needs_input_grad[2] else None
        return grad_x, grad_w, grad_b, None, None, None, None, None


def _is_default_atan(spike_grad) -> bool:
    if getattr(spike_grad, "__qualname__", "") != "atan.<locals>.inner":
        return False
    cells = dict(zip(spike_grad.__code__.co_freevars, (c.cell_contents for c in spike_grad.__closure__ or ())))
    return float(cells.get("alpha", float("nan"))) == ATAN_ALPHA


def supports_fast_path(net: DSQN) -> tuple[bool, str]:
    """Whether :func:`fast_q_values` reproduces ``net.forward`` (else use the module loop)."""
    if not all(_is_default_atan(lif.spike_grad) for lif in net.lifs[:-1]):
        return False, "only snnTorch's default surrogate (ATan, alpha=2) is implemented by the fast path"
    return True, ""


def fast_q_values(net: DSQN, raster: torch.Tensor) -> torch.Tensor:
    """raster (B, T, n_in) -> Q (B, n_actions), equal to ``net(raster)`` (outputs and gradients)."""
    cfg = net.cfg
    B, T, n_in = raster.shape
    x = raster.transpose(0, 1).reshape(T * B, n_in)
    beta = float(min(max(cfg.beta, 0.0), 1.0))
    zero_reset = cfg.reset == "zero"
    weights = net.effective_weights()
    for fc, w in zip(net.fcs[:-1], weights[:-1]):
        spikes = LinearLIF.apply(x, w, fc.bias, T, beta, float(cfg.threshold), zero_reset, cfg.reset_delay)
        x = spikes.reshape(T * B, fc.out_features)
    out = net.fcs[-1]
    beta_out = float(min(max(cfg.beta_out, 0.0), 1.0))
    if beta_out == 1.0:  # integrating readout: Q = W (sum_t s_t) + T b
        weighted = x.reshape(T, B, -1).sum(0)
        n_bias = float(T)
    else:
        decay = torch.tensor([beta_out ** (T - 1 - t) for t in range(T)], dtype=raster.dtype)
        weighted = torch.einsum("t,tbn->bn", decay, x.reshape(T, B, -1))
        n_bias = decay.sum()
    q = F.linear(weighted, weights[-1])
    if out.bias is not None:
        q = q + n_bias * out.bias
    return q


def module_q_values(net: DSQN, raster: torch.Tensor) -> torch.Tensor:
    """The straightforward snnTorch loop (``net.forward``): the reference the fast path must match."""
    return net(raster)
