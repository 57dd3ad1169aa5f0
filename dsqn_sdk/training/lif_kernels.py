"""Numba kernels for the LIF recurrence of the fast path (forward and its exact adjoint).

Arrays are (T, M) float32 with M = batch x neurons contiguous; every operation is float32,
in the same order as snnTorch ``Leaky``: the ``snntorch`` timing mode of :mod:`dsqn_sdk.neurons`.
:func:`lif_forward` / :func:`lif_backward`: reset_delay=True, where s_{t-1} is the reset flag r;
:func:`lif_forward_no_delay` / :func:`lif_backward_no_delay`: reset_delay=False (the reset in the
tick of the spike).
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


@njit(cache=True)
def lif_forward_no_delay(mems, spikes, resets, beta, thr, zero_reset):
    """reset_delay=False, in place: ``mems`` holds I_t on entry and u_t (before the reset) on exit.

    snnTorch ``Leaky(reset_delay=False)``, the ``snntorch`` timing mode of :mod:`dsqn_sdk.neurons`:
    r_t = [v_{t-1} > thr] (into ``resets``); u_t = (beta v + I) - r thr  |  beta ((1 - r) v) + I;
    s_t = [u_t > thr] (into ``spikes``); v_t = u_t - (s - r) thr  |  u_t - (s - r) u_t.
    """
    T, M = mems.shape
    one = np.float32(1.0)
    zero = np.float32(0.0)
    v = np.zeros(M, np.float32)  # v_{t-1}, the membrane after the reset
    for t in range(T):
        if zero_reset:
            for m in range(M):
                r = one if v[m] > thr else zero
                u = beta * ((one - r) * v[m]) + mems[t, m]
                s = one if u > thr else zero
                mems[t, m], spikes[t, m], resets[t, m] = u, s, r
                v[m] = u - (s - r) * u
        else:
            for m in range(M):
                r = one if v[m] > thr else zero
                u = (beta * v[m] + mems[t, m]) - r * thr
                s = one if u > thr else zero
                mems[t, m], spikes[t, m], resets[t, m] = u, s, r
                v[m] = u - (s - r) * thr


@njit(cache=True)
def lif_backward_no_delay(mems, spikes, resets, grad_spikes, out, beta, thr, k, half_alpha, zero_reset):
    """The exact adjoint of :func:`lif_forward_no_delay`: dL/dI_t = dL/du_t into ``out``.

    dL/du_t = a_t dL/ds_t + dv_t/du_t dL/dv_t with a_t = S'(u_t - thr) (ATan, as in lif_backward). The
    spike in snnTorch's immediate reset (v = u - (s - r) thr, resp. u - (s - r) u) carries the surrogate:
    dv_t/du_t = 1 - thr a_t (subtract), (1 - s_t + r_t) - u_t a_t (zero). The reset flag r is detached:
    dL/dv_{t-1} = beta dL/du_t (subtract), beta (1 - r_t) dL/du_t (zero).
    """
    T, M = mems.shape
    one = np.float32(1.0)
    grad_v = np.zeros(M, np.float32)  # dL/dv_t; v_{T-1} feeds nothing
    for t in range(T - 1, -1, -1):
        if zero_reset:
            for m in range(M):
                u, s, r = mems[t, m], spikes[t, m], resets[t, m]
                x = k * (u - thr)
                a = half_alpha / (one + x * x)
                g = a * grad_spikes[t, m] + ((one - s + r) - u * a) * grad_v[m]
                out[t, m] = g
                grad_v[m] = beta * (one - r) * g
        else:
            for m in range(M):
                x = k * (mems[t, m] - thr)
                a = half_alpha / (one + x * x)
                g = a * grad_spikes[t, m] + (one - thr * a) * grad_v[m]
                out[t, m] = g
                grad_v[m] = beta * g
