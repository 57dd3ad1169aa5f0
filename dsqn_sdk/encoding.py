"""Host-side input encoding, shared by every backend (spec: 'Encoding').

observation x (n features) -> signed two-neuron split (2n channels: channel
2i = max(x_i, 0), channel 2i+1 = max(-x_i, 0)) -> divide by the feature's
scale and clip to [0, clip_max] -> a generator turns the rate p into a raster:

* ``poisson``: Bernoulli per tick, spike iff u < p with u ~ U[0, 1) drawn as
  ``rng.random((T_sim, 2n))`` (tick-major) from the key's generator;
* ``regular``: deterministic, spike at tick t iff floor((t+1)p) > floor(t p);
* ``current``: the value p itself injected at every tick.

The generator of a key (seed, episode, step) is
``numpy.random.Generator(numpy.random.PCG64(numpy.random.SeedSequence([seed, episode, step])))``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np

from .format.model import GENERATORS, QSNNModel
from .spikes import raster_to_spike_lists


def signed_split(obs: np.ndarray) -> np.ndarray:
    """(..., n) -> (..., 2n) with interleaved positive/negative channels."""
    x = np.asarray(obs, dtype=np.float64)
    out = np.empty(x.shape[:-1] + (2 * x.shape[-1],), dtype=np.float64)
    out[..., 0::2] = np.maximum(x, 0.0)
    out[..., 1::2] = np.maximum(-x, 0.0)
    return out


@dataclass(frozen=True)
class RasterRule:
    """How one generator turns rates into a raster: the one formula every encoding path uses."""

    name: str
    stochastic: bool
    """needs one U[0, 1) draw per tick and channel (``uniforms``, the raster's shape)"""
    analog: bool
    """the raster carries the rates themselves, not spikes (no spike-list form)"""
    raster: Callable[[np.ndarray, int, np.ndarray | None], np.ndarray]
    """(rates (..., 2n) float64, T_sim, uniforms (..., T_sim, 2n) or None) -> float32 raster (..., T_sim, 2n)"""


def _poisson(p: np.ndarray, T: int, uniforms: np.ndarray | None) -> np.ndarray:
    return (uniforms < p[..., None, :]).astype(np.float32)   # spike iff u < p


def _regular(p: np.ndarray, T: int, uniforms: np.ndarray | None) -> np.ndarray:
    t = np.arange(T, dtype=np.float64)[:, None]
    q = p[..., None, :]
    return (np.floor((t + 1) * q) > np.floor(t * q)).astype(np.float32)


def _current(p: np.ndarray, T: int, uniforms: np.ndarray | None) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(p.astype(np.float32)[..., None, :], p.shape[:-1] + (T, p.shape[-1])))


RASTER_RULES: dict[str, RasterRule] = {rule.name: rule for rule in (
    RasterRule("poisson", stochastic=True, analog=False, raster=_poisson),
    RasterRule("regular", stochastic=False, analog=False, raster=_regular),
    RasterRule("current", stochastic=False, analog=True, raster=_current),
)}
"""generator name (the format's :data:`~dsqn_sdk.format.model.GENERATORS`) -> its rule"""
if set(RASTER_RULES) != set(GENERATORS):   # a generator the format names must have its rule here
    raise ImportError(f"encodings without a raster rule: {sorted(set(GENERATORS) ^ set(RASTER_RULES))}")

SPIKE_GENERATORS: frozenset[str] = frozenset(name for name, rule in RASTER_RULES.items() if not rule.analog)
"""the generators whose rasters are spikes (a backend that only takes spike lists supports these)"""


def raster_rule(generator: str) -> RasterRule:
    """The rule of ``generator``; ValueError naming the known ones otherwise."""
    try:
        return RASTER_RULES[generator]
    except KeyError:
        raise ValueError(f"unknown generator {generator!r}; the encodings are {', '.join(GENERATORS)}") from None


_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


@cache
def _compiled_regular():
    """The compiled regular encoding (dsqn_sdk._encoding_kernels), or None without numba."""
    try:
        from ._encoding_kernels import regular_rasters
    except ImportError:
        return None
    return regular_rasters


def key_rng(seed: int, episode: int, step: int) -> np.random.Generator:
    """The documented generator for one (seed, episode, step)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), int(episode), int(step)])))


@dataclass(frozen=True)
class Encoder:
    """Encodes observations for one model exactly as its file says."""

    generator: str
    feature_scale: np.ndarray
    clip_max: float
    T_sim: int

    def __post_init__(self) -> None:
        # whether the compiled regular encoding applies (see _regular_compiled), decided once
        scale = self.feature_scale
        fast = (self.generator == "regular" and _compiled_regular() is not None and type(scale) is np.ndarray
                and scale.dtype == np.float64 and scale.ndim == 1 and 0.0 < self.clip_max <= 1.0)
        object.__setattr__(self, "_fast_regular", fast)

    @classmethod
    def for_model(cls, model: QSNNModel) -> "Encoder":
        enc = model.metadata.encoding
        return cls(generator=enc.generator, feature_scale=np.asarray(model.feature_scale, dtype=np.float64),
                   clip_max=float(enc.clip_max), T_sim=model.T_sim)

    @property
    def rule(self) -> RasterRule:
        return raster_rule(self.generator)

    @property
    def stochastic(self) -> bool:
        """Whether the rasters depend on the (seed, episode, step) key."""
        return self.rule.stochastic

    @property
    def n_inputs(self) -> int:
        return 2 * int(self.feature_scale.shape[0])

    def rates(self, obs: np.ndarray) -> np.ndarray:
        """Per-channel rate p in [0, clip_max], shape (..., 2n), float64."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape[-1] != self.feature_scale.shape[0]:
            raise ValueError(f"observation has {obs.shape[-1]} features, the model expects "
                             f"{self.feature_scale.shape[0]}")
        scaled = signed_split(obs / self.feature_scale)
        return np.clip(scaled, 0.0, self.clip_max)

    def raster(self, obs: np.ndarray, seed: int = 0, episode: int = 0, step: int = 0) -> np.ndarray:
        """float32 raster (T_sim, 2n) for one observation and key."""
        if self._fast_regular:
            fast = self._regular_compiled(obs, 1)
            if fast is not None:
                return fast[0]
        rule = self.rule
        p = self.rates(obs)
        u = key_rng(seed, episode, step).random((self.T_sim, p.shape[-1])) if rule.stochastic else None
        return rule.raster(p, self.T_sim, u)

    def rasters(self, obs: np.ndarray, seed: int, episodes: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """float32 rasters (B, T_sim, 2n) for B observations; row b equals
        ``raster(obs[b], seed, episodes[b], steps[b])`` (rates computed once for the batch)."""
        if self._fast_regular:
            fast = self._regular_compiled(obs, 2)
            if fast is not None:
                return fast
        rule = self.rule
        p = self.rates(obs)
        if p.ndim != 2:
            raise ValueError(f"rasters() takes observations of shape (B, n), got {np.shape(obs)}")
        u = None
        if rule.stochastic:
            u = np.empty((p.shape[0], self.T_sim, p.shape[1]))
            for b in range(p.shape[0]):
                u[b] = key_rng(seed, episodes[b], steps[b]).random((self.T_sim, p.shape[1]))
        return rule.raster(p, self.T_sim, u)

    def _regular_compiled(self, obs: np.ndarray, ndim: int) -> np.ndarray | None:
        """The regular rasters (B, T_sim, 2n) of ``obs`` ((n,) for ndim 1, (B, n) for 2) from the compiled
        encoding, equal to the NumPy formula's; None for another input form (the NumPy code then runs,
        with its checks)."""
        scale = self.feature_scale
        if type(obs) is not np.ndarray or obs.ndim != ndim or obs.dtype not in _FLOATS or obs.shape[-1] != scale.shape[0]:
            return None
        batch = obs.reshape(-1, scale.shape[0])
        out = np.empty((batch.shape[0], self.T_sim, 2 * scale.shape[0]), dtype=np.float32)
        _compiled_regular()(batch, scale, float(self.clip_max), out)
        return out

    def spike_lists(self, obs: np.ndarray, seed: int = 0, episode: int = 0, step: int = 0) -> dict[int, list[int]]:
        """py-spinnaker2 style spike lists for one observation and key (not for ``current``)."""
        if self.rule.analog:
            raise ValueError(f"the {self.generator!r} generator injects analog values and has no spike-list form")
        return raster_to_spike_lists(self.raster(obs, seed, episode, step))
