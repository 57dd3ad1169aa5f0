"""numba kernel of the emulator: the same float32 operations as the NumPy engine, event-driven.

One compiled kernel serves both timing modes, every reset kind, single and
batched calls (cache=True keeps the compile cost to the first run on a
machine). Spike input adds the weight row of each active input (event
driven); analog input accumulates x_i * w_i over the nonzero inputs i in
increasing order, which the NumPy engine reproduces operation for operation.

Indices are uint64 throughout: numba then skips negative-index wraparound,
which lets LLVM vectorise the row additions and neuron updates (slicing
views instead costs a reference-count update per view, per layer and tick).

Layer k reads the active-input list ``act[k]``: the input raster for k = 0,
hidden layer k-1's spikes otherwise. In ``snntorch`` mode the layers run in
order, so layer k+1 sees layer k's spikes of the same tick; in ``spinnaker2``
mode they run in reverse order, so layer k+1 reads the list before layer k
overwrites it — its spikes of the previous tick (one tick per projection).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange, uint64

INPUT_OK = 0
INPUT_NOT_FINITE = 1
INPUT_NOT_BINARY = 2

# run_cfg entries
CFG_MODE, CFG_RESET_DELAY, CFG_ANALOG, CFG_T_SIM, CFG_TICKS, CFG_REC_SPIKES, CFG_REC_TRACE = range(7)
# layer_cfg columns
LAYER_N_IN, LAYER_N_OUT, LAYER_RESET, LAYER_HAS_BIAS, LAYER_DENSE = range(5)


@njit(cache=True)
def check_rasters(rasters, analog):
    """INPUT_OK, or why the rasters cannot be run (non-finite, or non-0/1 for spike input).

    One branch-free pass (so it vectorises): x - x is 0 exactly when x is finite.
    """
    not_finite = 0
    not_binary = 0
    for x in rasters.ravel():
        not_finite += (x - x) != 0
        not_binary += (x != 0) & (x != 1)
    if not_finite:
        return INPUT_NOT_FINITE
    if not analog and not_binary:
        return INPUT_NOT_BINARY
    return INPUT_OK


@njit(cache=True, inline="always")
def _add_rows(cur, wt, w_lo, n_out, act, a_lo, n_rows):
    """cur[:n_out] += the weight rows of the active inputs act[a_lo : a_lo + n_rows]."""
    for a in range(n_rows):
        row = w_lo + act[a_lo + a] * n_out
        for j in range(n_out):
            cur[j] += wt[row + j]


@njit(cache=True, inline="always")
def _add_dense(cur, wint, w_lo, n_in, n_out, spk, s_lo):
    """cur[:n_out] = W @ spike flags spk[s_lo : s_lo + n_in], in int32 (exact, so equal to the row sums)."""
    for j in range(n_out):
        row = w_lo + j * n_in
        acc = np.int32(0)
        for i in range(n_in):
            acc += spk[s_lo + i] * wint[row + i]
        cur[j] = np.float32(acc)


@njit(cache=True, inline="always")
def _add_input(cur, wt, w_lo, n_out, x, analog):
    """cur[:n_out] += the weight rows of the nonzero inputs x (times x for analog input); returns their count."""
    n_active = uint64(0)
    for i in range(uint64(x.shape[0])):
        xi = x[i]
        if xi != 0:
            n_active += uint64(1)
            row = w_lo + i * n_out
            if analog:
                for j in range(n_out):
                    cur[j] += xi * wt[row + j]
            else:
                for j in range(n_out):
                    cur[j] += wt[row + j]
    return n_active


@njit(cache=True, inline="always")
def _step_snntorch(v, cur, thr, beta, lo, n, reset, reset_delay, spk, s_lo):
    """One tick of snnTorch's Leaky on neurons lo..lo+n (same operations as the NumPy engine); spike
    flags into spk[s_lo:]."""
    one = np.float32(1.0)
    zero = np.float32(0.0)
    if reset == 0:
        for j in range(n):
            g = lo + j
            vp = v[g]
            th = thr[g]
            r = one if vp > th else zero
            u = beta[g] * vp + cur[j] - r * th
            s = u > th
            if not reset_delay:
                u = u - ((one if s else zero) - r) * th
            v[g] = u
            spk[s_lo + j] = s
    elif reset == 1:
        for j in range(n):
            g = lo + j
            vp = v[g]
            th = thr[g]
            r = one if vp > th else zero
            u = beta[g] * ((one - r) * vp) + cur[j]
            s = u > th
            if not reset_delay:
                u = u - ((one if s else zero) - r) * u
            v[g] = u
            spk[s_lo + j] = s
    else:
        for j in range(n):
            g = lo + j
            u = beta[g] * v[g] + cur[j]
            v[g] = u
            spk[s_lo + j] = u > thr[g]


@njit(cache=True, inline="always")
def _step_spinnaker2(v, cur, thr, beta, lo, n, reset, spk, s_lo):
    """One tick of lif_no_delay on neurons lo..lo+n: decay, integrate, strict threshold, immediate reset;
    spike flags into spk[s_lo:]."""
    zero = np.float32(0.0)
    for j in range(n):
        g = lo + j
        u = beta[g] * v[g] + cur[j]
        th = thr[g]
        s = u > th
        if reset == 0:
            u = u - th if s else u
        elif reset == 1:
            u = zero if s else u
        v[g] = u
        spk[s_lo + j] = s


@njit(cache=True)
def _max_layer_width(layer_cfg):
    maxn = uint64(1)
    for k in range(uint64(layer_cfg.shape[0])):
        maxn = max(maxn, layer_cfg[k, LAYER_N_IN], layer_cfg[k, LAYER_N_OUT])
    return maxn


@njit(cache=True)
def _simulate_sample(b, rasters, wt, wint, w_off, nparams, n_off, layer_cfg, rec_off, run_cfg, out, counts,
                     spk_rec, trace, v, cur, spk, act, nact):
    """Simulate sample b from rest; v, cur, spk, act, nact are scratch arrays (see run_batch)."""
    mode = run_cfg[CFG_MODE]
    reset_delay = run_cfg[CFG_RESET_DELAY] != 0
    analog = run_cfg[CFG_ANALOG] != 0
    T = run_cfg[CFG_T_SIM]
    ticks = run_cfg[CFG_TICKS]
    rec_spikes = run_cfg[CFG_REC_SPIKES] != 0
    rec_trace = run_cfg[CFG_REC_TRACE] != 0
    zero = np.float32(0.0)
    one_u = uint64(1)
    L = uint64(layer_cfg.shape[0])
    maxn = uint64(cur.shape[0])
    n_total = n_off[L]
    thr = nparams[0]
    beta = nparams[1]
    bias = nparams[2]
    n_in0 = layer_cfg[0, LAYER_N_IN]
    out_lo = n_off[L - one_u]
    n_act = layer_cfg[L - one_u, LAYER_N_OUT]

    for g in range(n_total):
        v[g] = zero
    for k in range(L):
        nact[k] = 0
    for g in range(uint64(spk.shape[0])):
        spk[g] = 0
    for c in range(uint64(counts.shape[1])):
        counts[b, c] = 0
    events = uint64(0)
    for t in range(ticks):
        for step in range(L):
            k = step if mode == 0 else L - one_u - step
            n_out = layer_cfg[k, LAYER_N_OUT]
            w_lo = w_off[k]
            for j in range(n_out):
                cur[j] = zero
            if k == 0:
                # snntorch: input tick t; spinnaker2: tick t-1 (one tick per projection). Either way
                # every input tick is read exactly once, so the input spikes are counted here.
                t_in = t if mode == 0 else t - one_u
                if (mode == 0 or t >= one_u) and t_in < T:
                    n_active = _add_input(cur, wt, w_lo, n_out, rasters[b, t_in], analog)
                    counts[b, 2] += n_active
                    if rec_spikes:
                        for i in range(n_in0):
                            if rasters[b, t_in, i] != 0:
                                spk_rec[b, t_in, i] = 1
                else:
                    n_active = uint64(0)
            else:
                n_active = nact[k]
                if layer_cfg[k, LAYER_DENSE] != 0:  # narrow layer: one int32 dot product per neuron
                    _add_dense(cur, wint, w_lo, layer_cfg[k, LAYER_N_IN], n_out, spk, k * maxn)
                else:
                    _add_rows(cur, wt, w_lo, n_out, act, k * maxn, n_active)
            events += n_active * n_out
            lo = n_off[k]
            if layer_cfg[k, LAYER_HAS_BIAS] != 0:
                for j in range(n_out):
                    cur[j] += bias[lo + j]
            if k == L - one_u:  # non-spiking readout: decay and integrate, no reset
                for j in range(n_out):
                    v[lo + j] = beta[lo + j] * v[lo + j] + cur[j]
                continue
            a_lo = (k + one_u) * maxn
            if mode == 0:
                _step_snntorch(v, cur, thr, beta, lo, n_out, layer_cfg[k, LAYER_RESET], reset_delay, spk, a_lo)
            else:
                _step_spinnaker2(v, cur, thr, beta, lo, n_out, layer_cfg[k, LAYER_RESET], spk, a_lo)
            r_lo = rec_off[k + one_u]
            if layer_cfg[k + one_u, LAYER_DENSE] != 0:  # the next layer reads the flags: just count them
                n_flags = np.int32(0)
                for j in range(n_out):
                    n_flags += spk[a_lo + j]
                n_spk = uint64(n_flags)
                if rec_spikes:
                    for j in range(n_out):
                        if spk[a_lo + j] != 0:
                            spk_rec[b, t, r_lo + j] = 1
            else:
                n_spk = uint64(0)
                for j in range(n_out):  # compact the spike flags into the next layer's active list
                    act[a_lo + n_spk] = j
                    n_spk += one_u if spk[a_lo + j] != 0 else uint64(0)
                if rec_spikes:
                    for a in range(n_spk):
                        spk_rec[b, t, r_lo + act[a_lo + a]] = 1
            nact[k + one_u] = n_spk
            counts[b, uint64(3) + k] += n_spk
        if rec_trace:
            for j in range(n_act):
                trace[b, t, j] = v[out_lo + j]
    for j in range(n_act):
        out[b, j] = v[out_lo + j]
    counts[b, 0] = events
    counts[b, 1] = n_total * ticks


@njit(cache=True)
def run_batch(rasters, wt, wint, w_off, nparams, n_off, layer_cfg, rec_off, run_cfg, out, counts, spk_rec, trace):
    """Simulate every raster of ``rasters`` (B, T_sim, n_in) in turn; fills out, counts and the records.

    Integer arrays are uint64. Returns an INPUT_* code; nothing is simulated unless it is INPUT_OK.
    """
    code = check_rasters(rasters, run_cfg[CFG_ANALOG] != 0)
    if code != INPUT_OK:
        return code
    maxn = _max_layer_width(layer_cfg)
    L = layer_cfg.shape[0]
    v = np.zeros(n_off[L], np.float32)
    cur = np.zeros(maxn, np.float32)
    spk = np.zeros(L * maxn, np.int32)  # spk[k*maxn:] = spike flags feeding layer k
    act = np.zeros(L * maxn, np.uint64)  # act[k*maxn:] = active inputs of layer k
    nact = np.zeros(L, np.uint64)
    for b in range(uint64(rasters.shape[0])):
        _simulate_sample(b, rasters, wt, wint, w_off, nparams, n_off, layer_cfg, rec_off, run_cfg, out, counts,
                         spk_rec, trace, v, cur, spk, act, nact)
    return INPUT_OK


@njit(cache=True, parallel=True)
def run_batch_parallel(rasters, wt, wint, w_off, nparams, n_off, layer_cfg, rec_off, run_cfg, out, counts,
                       spk_rec, trace, n_chunks):
    """As :func:`run_batch`, with the samples split into ``n_chunks`` contiguous chunks run on numba's
    threads (each sample is independent and computed by the same code, so results are identical)."""
    code = check_rasters(rasters, run_cfg[CFG_ANALOG] != 0)
    if code != INPUT_OK:
        return code
    maxn = _max_layer_width(layer_cfg)
    L = layer_cfg.shape[0]
    B = rasters.shape[0]
    n_chunks = max(1, min(B, n_chunks))
    for c in prange(n_chunks):
        v = np.zeros(n_off[L], np.float32)
        cur = np.zeros(maxn, np.float32)
        spk = np.zeros(L * maxn, np.int32)  # spk[k*maxn:] = spike flags feeding layer k
        act = np.zeros(L * maxn, np.uint64)
        nact = np.zeros(L, np.uint64)
        for b in range(uint64(c * B // n_chunks), uint64((c + 1) * B // n_chunks)):
            _simulate_sample(b, rasters, wt, wint, w_off, nparams, n_off, layer_cfg, rec_off, run_cfg, out,
                             counts, spk_rec, trace, v, cur, spk, act, nact)
    return INPUT_OK


@njit(cache=True)
def fill_raster_from_events(inputs, ticks, n_inputs, T_sim, raster):
    """Set raster[t, i] = 1 for each event (inputs[a], ticks[a]), grouped by input in the caller's order.

    Returns INPUT_OK, or INPUT_NOT_FINITE as a generic "invalid" code when an index or tick is out of
    range or a group's ticks are not strictly increasing (the caller then reports the precise problem).
    """
    for a in range(inputs.shape[0]):
        i = inputs[a]
        t = ticks[a]
        if i < 0 or i >= n_inputs or t < 0 or t >= T_sim:
            return INPUT_NOT_FINITE
        if a > 0 and inputs[a - 1] == i and ticks[a - 1] >= t:
            return INPUT_NOT_FINITE
        raster[t, i] = 1
    return INPUT_OK
