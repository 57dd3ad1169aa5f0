"""Numba kernels for the LIF recurrence of the fast path (forward and its exact adjoint).

Arrays are (T, M) float32 with M = batch x neurons contiguous; every operation is float32,
in the same order as snnTorch ``Leaky`` (reset_delay=True): the ``snntorch`` timing mode of
:mod:`dsqn_sdk.dynamics`, where s_{t-1} is the reset flag r.
The loops are branch-free so that they vectorise.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def lif_forward(mems, spikes, beta, thr, zero_reset):
    """In place: ``mems`` holds I_t on entry and mem_t on exit; ``spikes`` (float32 0/1) gets s_t."""
    T, M = mems.shape
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for m in range(M):
        spikes[0, m] = one if mems[0, m] > thr else zero
    for t in range(1, T):
        if zero_reset:
            for m in range(M):
                v = beta * ((one - spikes[t - 1, m]) * mems[t - 1, m]) + mems[t, m]
                mems[t, m] = v
                spikes[t, m] = one if v > thr else zero
        else:
            for m in range(M):
                v = (beta * mems[t - 1, m] + mems[t, m]) - spikes[t - 1, m] * thr
                mems[t, m] = v
                spikes[t, m] = one if v > thr else zero


@njit(cache=True)
def lif_backward(mems, spikes, grad_spikes, out, beta, thr, k, half_alpha, zero_reset):
    """dL/dI_t into ``out``: g_t = dL/ds_t * S'(mem_t - thr) + dmem_{t+1}/dmem_t * g_{t+1}.

    S'(u) = half_alpha / (1 + (k u)^2) with k = pi alpha / 2 (ATan); dmem_{t+1}/dmem_t is beta
    (subtract) or beta (1 - s_t) (zero reset): the reset signal is detached, as in snnTorch.
    """
    T, M = mems.shape
    one = np.float32(1.0)
    for m in range(M):
        u = k * (mems[T - 1, m] - thr)
        out[T - 1, m] = half_alpha / (one + u * u) * grad_spikes[T - 1, m]
    for t in range(T - 2, -1, -1):
        if zero_reset:
            for m in range(M):
                u = k * (mems[t, m] - thr)
                out[t, m] = half_alpha / (one + u * u) * grad_spikes[t, m] \
                    + beta * (one - spikes[t, m]) * out[t + 1, m]
        else:
            for m in range(M):
                u = k * (mems[t, m] - thr)
                out[t, m] = half_alpha / (one + u * u) * grad_spikes[t, m] + beta * out[t + 1, m]
