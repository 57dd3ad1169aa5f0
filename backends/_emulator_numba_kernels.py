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
CFG_MODE, CFG_RESET_DELAY, CFG_ANALOG, CFG_T_SIM, CFG_TICKS, CFG_REC_SPIKES, CFG_REC_TRACE, CFG_PATH = range(8)
# layout columns: one row per layer, then a totals row (LAYER_N_OFF: all neurons, LAYER_REC_OFF: all
# recorded neurons, LAYER_N_IN: the widest layer)
LAYER_N_IN, LAYER_N_OUT, LAYER_RESET, LAYER_HAS_BIAS, LAYER_W_OFF, LAYER_N_OFF, LAYER_REC_OFF = range(7)
# the layout's last row: byte offsets of the model arrays in the model blob (see pack_model)
MODEL_SECTIONS = ("wt", "wint", "wt8", "thr", "beta", "bias")
BLOB_ALIGN = 64
# CFG_PATH: how spike-fed layers sum their input
PATH_AUTO, PATH_GATHER, PATH_DENSE = (np.uint64(c) for c in range(3))
# cost model of _use_dense, in units of one gathered weight
GATHER_ROW = np.uint64(60)
DENSE_ROW = np.uint64(24)
DENSE_PER_INPUT_X4 = np.uint64(5)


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
def _gather_rows(acc, wt8, w_lo, n_out, act, a_lo, n_rows):
    """acc[:n_out] = sum of the int8 weight rows of the active inputs act[a_lo : a_lo + n_rows], in int32.

    Rows are summed four at a time in int16 (|4 x 128| fits), then widened: fewer passes over acc.
    """
    for j in range(n_out):
        acc[j] = 0
    four = uint64(4)
    a = uint64(0)
    while a + four <= n_rows:
        r0 = w_lo + act[a_lo + a] * n_out
        r1 = w_lo + act[a_lo + a + uint64(1)] * n_out
        r2 = w_lo + act[a_lo + a + uint64(2)] * n_out
        r3 = w_lo + act[a_lo + a + uint64(3)] * n_out
        for j in range(n_out):
            acc[j] += np.int32((np.int16(wt8[r0 + j]) + np.int16(wt8[r1 + j]))
                               + (np.int16(wt8[r2 + j]) + np.int16(wt8[r3 + j])))
        a += four
    while a < n_rows:
        row = w_lo + act[a_lo + a] * n_out
        for j in range(n_out):
            acc[j] += np.int32(wt8[row + j])
        a += uint64(1)


@njit(cache=True, inline="always")
def _dense_dot(acc, wint, w_lo, n_in, n_out, spk, s_lo):
    """acc[:n_out] = W @ spike flags spk[s_lo : s_lo + n_in], one int32 dot product per neuron."""
    for j in range(n_out):
        row = w_lo + j * n_in
        s = np.int32(0)
        for i in range(n_in):
            s += spk[s_lo + i] * wint[row + i]
        acc[j] = s


@njit(cache=True, inline="always")
def _use_dense(n_active, n_in, n_out, path):
    """Row gather or dense dot for this layer and tick, from the spike count just measured.

    The cost model (in units of one gathered weight) was fitted on x86-64 with AVX-512: a gathered row
    costs GATHER_ROW + n_out, a dense neuron DENSE_ROW + DENSE_PER_INPUT x n_in. ``path`` forces one.
    """
    if path != PATH_AUTO:
        return path == PATH_DENSE
    gather = n_active * (GATHER_ROW + n_out)
    dense = n_out * (DENSE_ROW + (DENSE_PER_INPUT_X4 * n_in) // uint64(4))
    return dense < gather


@njit(cache=True, inline="always")
def _add_analog(cur, wt, w_lo, n_out, rasters, b, t):
    """cur[:n_out] += x_i times the float32 weight row of each nonzero analog input x_i = rasters[b, t, i],
    in increasing i."""
    for i in range(uint64(rasters.shape[2])):
        xi = rasters[b, t, i]
        if xi != 0:
            row = w_lo + i * n_out
            for j in range(n_out):
                cur[j] += xi * wt[row + j]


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
def _simulate_sample(b, rasters, wt, wt8, wint, thr, beta, bias, layout, run_cfg, out, counts, spk_rec, trace,
                     v, cur, acc, spk, act, nact):
    """Simulate sample b from rest; v, cur, acc, spk, act, nact are scratch arrays (see run_batch).

    Layer k's summation (gather or dense) is chosen when its input spikes are counted: for k = 0 from the
    input tick, for k > 0 by layer k-1 right after it fires (kept in nact[L + k], which matters in
    spinnaker2 mode where layer k runs before layer k-1 and reads last tick's spikes).

    Spike-fed layers sum exact integers in int32 (row gather or dense dot, whichever the layer's spike
    count makes cheaper) and convert once to float32: the same value as the float32 row sums, since
    every partial sum is an integer below 2**24. Analog input keeps float32 x*w in input order.
    """
    mode = run_cfg[CFG_MODE]
    reset_delay = run_cfg[CFG_RESET_DELAY] != 0
    analog = run_cfg[CFG_ANALOG] != 0
    T = run_cfg[CFG_T_SIM]
    ticks = run_cfg[CFG_TICKS]
    rec_spikes = run_cfg[CFG_REC_SPIKES] != 0
    rec_trace = run_cfg[CFG_REC_TRACE] != 0
    path = run_cfg[CFG_PATH]
    zero = np.float32(0.0)
    one_u = uint64(1)
    L = uint64(layout.shape[0] - 2)
    maxn = uint64(cur.shape[0])
    n_total = layout[L, LAYER_N_OFF]
    n_in0 = layout[0, LAYER_N_IN]
    out_lo = layout[L - one_u, LAYER_N_OFF]
    n_act = layout[L - one_u, LAYER_N_OUT]

    for g in range(n_total):
        v[g] = zero
    for k in range(uint64(nact.shape[0])):
        nact[k] = 0
    for g in range(uint64(spk.shape[0])):
        spk[g] = 0
    for c in range(uint64(counts.shape[1])):
        counts[b, c] = 0
    events = uint64(0)
    for t in range(ticks):
        for step in range(L):
            k = step if mode == 0 else L - one_u - step
            n_in = layout[k, LAYER_N_IN]
            n_out = layout[k, LAYER_N_OUT]
            w_lo = layout[k, LAYER_W_OFF]
            a_in = k * maxn
            if k == 0:
                # snntorch: input tick t; spinnaker2: tick t-1 (one tick per projection). Either way
                # every input tick is read exactly once, so the input spikes are counted here.
                t_in = t if mode == 0 else t - one_u
                n_active = uint64(0)
                if (mode == 0 or t >= one_u) and t_in < T:
                    for i in range(n_in0):  # active list and flags of this input tick
                        act[n_active] = i
                        on = rasters[b, t_in, i] != 0
                        spk[i] = on
                        n_active += one_u if on else uint64(0)
                    counts[b, 2] += n_active
                    if rec_spikes:
                        for a in range(n_active):
                            spk_rec[b, t_in, act[a]] = 1
                    if analog:
                        for j in range(n_out):
                            cur[j] = zero
                        _add_analog(cur, wt, w_lo, n_out, rasters, b, t_in)
                else:
                    for i in range(n_in0):
                        spk[i] = 0
                spike_fed = not analog
                dense = _use_dense(n_active, n_in, n_out, path)
            else:
                n_active = nact[k]
                dense = nact[L + k] != 0
                spike_fed = True
            if spike_fed:
                if dense:
                    _dense_dot(acc, wint, w_lo, n_in, n_out, spk, a_in)
                else:
                    _gather_rows(acc, wt8, w_lo, n_out, act, a_in, n_active)
                for j in range(n_out):
                    cur[j] = np.float32(acc[j])
            elif n_active == 0:
                for j in range(n_out):
                    cur[j] = zero
            events += n_active * n_out
            lo = layout[k, LAYER_N_OFF]
            if layout[k, LAYER_HAS_BIAS] != 0:
                for j in range(n_out):
                    cur[j] += bias[lo + j]
            if k == L - one_u:  # non-spiking readout: decay and integrate, no reset
                for j in range(n_out):
                    v[lo + j] = beta[lo + j] * v[lo + j] + cur[j]
                continue
            a_lo = (k + one_u) * maxn
            if mode == 0:
                _step_snntorch(v, cur, thr, beta, lo, n_out, layout[k, LAYER_RESET], reset_delay, spk, a_lo)
            else:
                _step_spinnaker2(v, cur, thr, beta, lo, n_out, layout[k, LAYER_RESET], spk, a_lo)
            n_flags = np.int32(0)
            for j in range(n_out):
                n_flags += spk[a_lo + j]
            n_spk = uint64(n_flags)
            # the next layer's summation, chosen now from this spike count; only a gather needs the list
            dense_next = _use_dense(n_spk, n_out, layout[k + one_u, LAYER_N_OUT], path)
            nact[L + k + one_u] = dense_next
            if not dense_next:
                n_spk = uint64(0)
                for j in range(n_out):  # compact the spike flags into the next layer's active list
                    act[a_lo + n_spk] = j
                    n_spk += one_u if spk[a_lo + j] != 0 else uint64(0)
            if rec_spikes:
                r_lo = layout[k + one_u, LAYER_REC_OFF]
                for j in range(n_out):
                    if spk[a_lo + j] != 0:
                        spk_rec[b, t, r_lo + j] = 1
            nact[k + one_u] = n_spk
            counts[b, uint64(3) + k] += n_spk
        if rec_trace:
            for j in range(n_act):
                trace[b, t, j] = v[out_lo + j]
    for j in range(n_act):
        out[b, j] = v[out_lo + j]
    counts[b, 0] = events
    counts[b, 1] = n_total * ticks


def _aligned(n_bytes):
    return (n_bytes + BLOB_ALIGN - 1) // BLOB_ALIGN * BLOB_ALIGN


def pack_model(sections):
    """One uint8 blob holding the arrays of ``sections`` (MODEL_SECTIONS order), each 64-byte aligned,
    and the row of their byte offsets (plus the end) for the layout. One array crosses into the kernel
    instead of six: every array argument costs time at each call."""
    offsets = [0]
    for a in sections:
        offsets.append(offsets[-1] + _aligned(a.nbytes))
    blob = np.zeros(offsets[-1], np.uint8)
    for a, lo in zip(sections, offsets):
        blob[lo:lo + a.nbytes] = np.ascontiguousarray(a).view(np.uint8).ravel()
    return blob, offsets


def scratch_bytes(layout):
    """Bytes of a sample's scratch blob (see _scratch_views)."""
    f32, i32, u64 = _scratch_lengths(layout)
    return _aligned(4 * f32) + _aligned(4 * i32) + 8 * u64


@njit(cache=True, inline="always")
def _scratch_lengths(layout):
    """float32 (v, cur), int32 (acc, spk), uint64 (act, nact) lengths."""
    L = layout.shape[0] - 2
    maxn = layout[L, LAYER_N_IN]
    n_total = layout[L, LAYER_N_OFF]
    return n_total + maxn, maxn + L * maxn, L * maxn + 2 * L


@njit(cache=True, inline="always")
def _model_views(model, layout):
    """wt, wint, wt8, thr, beta, bias: typed views of the model blob."""
    o = layout[layout.shape[0] - 1]
    return (model[o[0]:o[1]].view(np.float32), model[o[1]:o[2]].view(np.int32), model[o[2]:o[3]].view(np.int8),
            model[o[3]:o[4]].view(np.float32), model[o[4]:o[5]].view(np.float32), model[o[5]:o[6]].view(np.float32))


@njit(cache=True, inline="always")
def _run_samples(lo, hi, rasters, model, layout, run_cfg, out, counts, spk_rec, trace, scratch):
    """Samples lo..hi-1 on one scratch blob (scratch_bytes(layout) bytes)."""
    wt, wint, wt8, thr, beta, bias = _model_views(model, layout)
    L = uint64(layout.shape[0] - 2)
    maxn = layout[L, LAYER_N_IN]
    n_total = layout[L, LAYER_N_OFF]
    n_f32, n_i32, n_u64 = _scratch_lengths(layout)
    align = uint64(BLOB_ALIGN)
    b_i32 = (uint64(4) * n_f32 + align - uint64(1)) // align * align
    b_u64 = b_i32 + (uint64(4) * n_i32 + align - uint64(1)) // align * align
    f32s = scratch[:uint64(4) * n_f32].view(np.float32)
    i32s = scratch[b_i32:b_i32 + uint64(4) * n_i32].view(np.int32)
    u64s = scratch[b_u64:b_u64 + uint64(8) * n_u64].view(np.uint64)
    v = f32s[:n_total]
    cur = f32s[n_total:n_total + maxn]
    acc = i32s[:maxn]
    spk = i32s[maxn:maxn + L * maxn]  # spk[k*maxn:] = spike flags feeding layer k
    act = u64s[:L * maxn]  # act[k*maxn:] = active inputs of layer k
    nact = u64s[L * maxn:L * maxn + uint64(2) * L]  # spike count feeding layer k, then 1 if it sums densely
    for b in range(lo, hi):
        _simulate_sample(b, rasters, wt, wt8, wint, thr, beta, bias, layout, run_cfg, out, counts, spk_rec, trace,
                         v, cur, acc, spk, act, nact)


@njit(cache=True)
def run_batch(rasters, model, layout, run_cfg, out, counts, spk_rec, trace, scratch):
    """Simulate every raster of ``rasters`` (B, T_sim, n_in) in turn; fills out, counts and the records.

    ``model``: the blob of pack_model; integer arrays are uint64; ``scratch``: uint8, scratch_bytes(layout)
    long. Returns an INPUT_* code; nothing is simulated unless it is INPUT_OK.
    """
    code = check_rasters(rasters, run_cfg[CFG_ANALOG] != 0)
    if code != INPUT_OK:
        return code
    _run_samples(uint64(0), uint64(rasters.shape[0]), rasters, model, layout, run_cfg, out, counts, spk_rec, trace,
                 scratch)
    return INPUT_OK


@njit(cache=True)
def run_single(rasters, model, layout, run_cfg, out, counts, spk_rec, trace, scratch):
    """As :func:`run_batch` for one sample (B = 1), returning its action (the first largest output,
    as numpy.argmax: a NaN counts as largest) or minus the INPUT_* code."""
    code = run_batch(rasters, model, layout, run_cfg, out, counts, spk_rec, trace, scratch)
    if code != INPUT_OK:
        return -code
    best = 0
    for j in range(out.shape[1]):
        x = out[0, j]
        if x != x:
            return j
        if x > out[0, best]:
            best = j
    return best


@njit(cache=True, parallel=True)
def run_batch_parallel(rasters, model, layout, run_cfg, out, counts, spk_rec, trace, n_chunks, n_scratch):
    """As :func:`run_batch`, with the samples split into ``n_chunks`` contiguous chunks run on numba's
    threads, each with its own scratch of ``n_scratch`` bytes (each sample is independent and computed by
    the same code, so results are identical)."""
    code = check_rasters(rasters, run_cfg[CFG_ANALOG] != 0)
    if code != INPUT_OK:
        return code
    B = rasters.shape[0]
    n_chunks = max(1, min(B, n_chunks))
    for c in prange(n_chunks):
        scratch = np.zeros(n_scratch, np.uint8)
        _run_samples(uint64(c * B // n_chunks), uint64((c + 1) * B // n_chunks), rasters, model, layout, run_cfg,
                     out, counts, spk_rec, trace, scratch)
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
