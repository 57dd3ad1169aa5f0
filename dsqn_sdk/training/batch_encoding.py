"""Batched observation -> raster encoding for training, identical to :class:`dsqn_sdk.encoding.Encoder`.

The raster formula is the encoder's own rule (:class:`dsqn_sdk.encoding.RasterRule`), so for the
deterministic generators (``regular``, ``current``) the rasters here are the same numbers
``Encoder.raster`` gives for every observation, and a converted model sees exactly the inputs it was
trained on.

A stochastic generator (``poisson``): training draws fresh uniforms per forward pass from a seeded
``torch.Generator``, with the same rates p = ``Encoder.rates(obs)`` and the same rule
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
    """obs (B, n) -> float32 rasters (B, T, 2n) by the encoder's own rule (:data:`dsqn_sdk.encoding.RASTER_RULES`),
    equal per row to ``encoder.raster(obs[b])`` for a deterministic generator; a stochastic one draws its
    uniforms from ``generator``."""
    rule = encoder.rule
    p = encoder.rates(np.asarray(obs, dtype=np.float64))  # (B, 2n) float64
    uniforms = None
    if rule.stochastic:
        uniforms = torch.rand((p.shape[0], encoder.T_sim, p.shape[1]), generator=generator,
                              dtype=torch.float64).numpy()
    return torch.from_numpy(rule.raster(p, encoder.T_sim, uniforms))
