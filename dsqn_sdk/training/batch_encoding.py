"""Batched observation -> raster encoding for training, identical to :class:`dsqn_sdk.encoding.Encoder`.

``regular`` and ``current`` are deterministic: the rasters here are the same numbers
``Encoder.raster`` gives for every observation (same float64 rate formula, same tick rule),
so a converted model sees exactly the inputs it was trained on.

``poisson``: training draws a fresh Bernoulli raster per forward pass from a seeded
``torch.Generator`` with the same rates p = ``Encoder.rates(obs)`` and the same rule
(spike iff u < p, u ~ U[0, 1)). The distribution is identical to deployment; the random
stream is not the deployment key stream ``PCG64(SeedSequence([seed, episode, step]))``
(that stream is used for the acting forward pass, see ``loop.py``).
"""

from __future__ import annotations

import numpy as np
import torch

from ..encoding import Encoder


def encoder_for(generator: str, feature_scale: list[float], clip_max: float, T_sim: int) -> Encoder:
    """The shared encoder for a checkpoint config's encoding fields."""
    return Encoder(generator=generator, feature_scale=np.asarray(feature_scale, dtype=np.float64),
                   clip_max=float(clip_max), T_sim=int(T_sim))


def batch_rasters(encoder: Encoder, obs: np.ndarray, generator: torch.Generator | None = None) -> torch.Tensor:
    """obs (B, n) -> float32 rasters (B, T, 2n), equal per row to ``encoder.raster(obs[b])`` (regular/current)."""
    p = encoder.rates(np.asarray(obs, dtype=np.float64))  # (B, 2n) float64
    T = encoder.T_sim
    if encoder.generator == "regular":
        t = np.arange(T, dtype=np.float64)[None, :, None]
        ras = (np.floor((t + 1) * p[:, None, :]) > np.floor(t * p[:, None, :])).astype(np.float32)
        return torch.from_numpy(ras)
    if encoder.generator == "current":
        return torch.from_numpy(np.ascontiguousarray(
            np.broadcast_to(p.astype(np.float32)[:, None, :], (p.shape[0], T, p.shape[1]))))
    if encoder.generator == "poisson":
        u = torch.rand((p.shape[0], T, p.shape[1]), generator=generator, dtype=torch.float64)
        return (u < torch.from_numpy(p)[:, None, :]).to(torch.float32)
    raise ValueError(f"unknown generator {encoder.generator!r}")
