"""numba kernel of the emulator: the same float32 operations as the NumPy engine, event-driven.

One compiled kernel serves both timing modes, every reset kind, single and
batched calls (cache=True keeps the compile cost to the first run on a
machine). Spike input adds the weight row of each active input (event
driven); analog input accumulates x_i * w_i over the nonzero inputs i in
increasing order, which the NumPy engine reproduces operation for operation.

Layer k reads the active-input list ``act[k]``: the input raster for k = 0,
hidden layer k-1's spikes otherwise. In ``snntorch`` mode the layers run in
order, so layer k+1 sees layer k's spikes of the same tick; in ``spinnaker2``
mode they run in reverse order, so layer k+1 reads the list before layer k
overwrites it — its spikes of the previous tick (one tick per projection).
"""

from __future__ import annotations

import numpy as np
from numba import njit

INPUT_OK = 0
INPUT_NOT_FINITE = 1
INPUT_NOT_BINARY = 2

# run_cfg entries
CFG_MODE, CFG_RESET_DELAY, CFG_ANALOG, CFG_T_SIM, CFG_TICKS, CFG_REC_SPIKES, CFG_REC_TRACE = range(7)
# layer_cfg columns
LAYER_N_IN, LAYER_N_OUT, LAYER_RESET, LAYER_HAS_BIAS = range(4)


@njit(cache=True)
def check_rasters(rasters, analog):
    """INPUT_OK, or why the rasters cannot be run (non-finite, or non-0/1 for spike input)."""
    flat = rasters.ravel()
    for x in flat:
        if not np.isfinite(x):
            return INPUT_NOT_FINITE
    if not analog:
        for x in flat:
            if x != 0 and x != 1:
                return INPUT_NOT_BINARY
    return INPUT_OK


@njit(cache=True)
def run_batch(rasters, wt, w_off, nparams, n_off, layer_cfg, rec_off, run_cfg, out, counts, spk_rec, trace):
    """Simulate every raster of ``rasters`` (B, T_sim, n_in); fills out, counts and the records.

    Returns an INPUT_* code; nothing is simulated unless it is INPUT_OK.
    """
    mode = run_cfg[CFG_MODE]
    reset_delay = run_cfg[CFG_RESET_DELAY] != 0
    analog = run_cfg[CFG_ANALOG] != 0
    T = run_cfg[CFG_T_SIM]
    ticks = run_cfg[CFG_TICKS]
    rec_spikes = run_cfg[CFG_REC_SPIKES] != 0
    rec_trace = run_cfg[CFG_REC_TRACE] != 0
    code = check_rasters(rasters, analog)
    if code != INPUT_OK:
        return code

    one = np.float32(1.0)
    zero = np.float32(0.0)
    B = rasters.shape[0]
    L = layer_cfg.shape[0]
    n_total = n_off[L]
    maxn = 1
    for k in range(L):
        maxn = max(maxn, layer_cfg[k, LAYER_N_IN], layer_cfg[k, LAYER_N_OUT])
    thr = nparams[0]
    beta = nparams[1]
    bias = nparams[2]
    v = np.zeros(n_total, np.float32)
    cur = np.zeros(maxn, np.float32)
    act = np.zeros((L, maxn), np.int64)
    nact = np.zeros(L, np.int64)
    out_lo = n_off[L - 1]
    n_act = layer_cfg[L - 1, LAYER_N_OUT]

    for b in range(B):
        v[:] = zero
        nact[:] = 0
        for c in range(counts.shape[1]):
            counts[b, c] = 0
        n_in0 = layer_cfg[0, LAYER_N_IN]
        for t in range(T):
            for i in range(n_in0):
                if rasters[b, t, i] != 0:
                    counts[b, 2] += 1
                    if rec_spikes:
                        spk_rec[b, t, i] = 1
        events = 0
        for t in range(ticks):
            for step in range(L):
                k = step if mode == 0 else L - 1 - step
                n_in = layer_cfg[k, LAYER_N_IN]
                n_out = layer_cfg[k, LAYER_N_OUT]
                base = w_off[k]
                for j in range(n_out):
                    cur[j] = zero
                if k == 0:
                    t_in = t if mode == 0 else t - 1
                    n_active = 0
                    if 0 <= t_in < T:
                        for i in range(n_in):
                            x = rasters[b, t_in, i]
                            if x != 0:
                                n_active += 1
                                row = base + i * n_out
                                if analog:
                                    for j in range(n_out):
                                        cur[j] += x * wt[row + j]
                                else:
                                    for j in range(n_out):
                                        cur[j] += wt[row + j]
                else:
                    n_active = nact[k]
                    for a in range(n_active):
                        row = base + act[k, a] * n_out
                        for j in range(n_out):
                            cur[j] += wt[row + j]
                events += n_active * n_out
                lo = n_off[k]
                if layer_cfg[k, LAYER_HAS_BIAS] != 0:
                    for j in range(n_out):
                        cur[j] += bias[lo + j]
                if k == L - 1:  # non-spiking readout: decay and integrate, no reset
                    for j in range(n_out):
                        v[lo + j] = beta[lo + j] * v[lo + j] + cur[j]
                    continue
                reset = layer_cfg[k, LAYER_RESET]
                n_spk = 0
                for j in range(n_out):
                    g = lo + j
                    vp = v[g]
                    th = thr[g]
                    be = beta[g]
                    if mode == 0:  # snnTorch Leaky, reset flag from the stored membrane
                        r = one if vp > th else zero
                        if reset == 0:
                            u = be * vp + cur[j] - r * th
                        elif reset == 1:
                            u = be * ((one - r) * vp) + cur[j]
                        else:
                            u = be * vp + cur[j]
                        s = u > th
                        if not reset_delay and reset != 2:
                            d = (one if s else zero) - r
                            if reset == 0:
                                u = u - d * th
                            else:
                                u = u - d * u
                    else:  # lif_no_delay: immediate reset
                        u = be * vp + cur[j]
                        s = u > th
                        if s:
                            if reset == 0:
                                u = u - th
                            elif reset == 1:
                                u = zero
                    v[g] = u
                    if s:
                        act[k + 1, n_spk] = j
                        n_spk += 1
                        if rec_spikes:
                            spk_rec[b, t, rec_off[k + 1] + j] = 1
                nact[k + 1] = n_spk
                counts[b, 3 + k] += n_spk
            if rec_trace:
                for j in range(n_act):
                    trace[b, t, j] = v[out_lo + j]
        for j in range(n_act):
            out[b, j] = v[out_lo + j]
        counts[b, 0] = events
        counts[b, 1] = n_total * ticks
    return INPUT_OK
