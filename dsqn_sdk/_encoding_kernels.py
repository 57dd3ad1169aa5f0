"""Compiled form of the ``regular`` encoding of :mod:`dsqn_sdk.encoding`, for speed in the closed loop.

Per channel it computes the rate p with the same float64 division as the NumPy code, then the same tick
rule floor((t + 1) p) > floor(t p). The spike pattern depends on p only through that comparison, which
is False for p = NaN, +0.0 and -0.0 alike, so the rasters equal the NumPy ones bit for bit although the
clipping below maps NaN to 0 where NumPy keeps it.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")   # IEEE division: x / 0 is +-inf or NaN, as in NumPy
def regular_rasters(obs, feature_scale, clip_max, out):
    """out[b] = the regular raster (T, 2n) of observation obs[b] (n features), for obs (B, n) and a
    float32 ``out`` (B, T, 2n); ``clip_max`` must lie in (0, 1]."""
    B, n = obs.shape
    T = out.shape[1]
    p = np.empty(2 * n)
    for b in range(B):
        for i in range(n):   # channel 2i: max(x, 0), channel 2i+1: max(-x, 0), both clipped
            x = np.float64(obs[b, i]) / feature_scale[i]
            pos = x if x > 0.0 else 0.0
            neg = -x if -x > 0.0 else 0.0
            p[2 * i] = pos if pos < clip_max else clip_max
            p[2 * i + 1] = neg if neg < clip_max else clip_max
        for t in range(T):
            for c in range(2 * n):
                out[b, t, c] = np.floor((t + 1.0) * p[c]) > np.floor(t * p[c])
