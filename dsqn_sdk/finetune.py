"""Closed-loop weight fine-tuning on the target backend: an evolution strategy on the int8 weights.

Threshold tuning (:mod:`dsqn_sdk.tuning`) moves one scale per layer. This module moves the integer
weights themselves, judged only by the return the deployed network earns on the backend, so the
rounding of the conversion, the backend's arithmetic and its timing mode are all part of what is
optimised. It is the natural-evolution-strategy gradient estimate with antithetic pairs and rank
fitness shaping (Salimans et al. 2017, "Evolution Strategies as a Scalable Alternative to
Reinforcement Learning"), applied to integer weights:

1. a float copy ``m`` of each chosen layer's weights starts at the file's integers;
2. each iteration draws ``pairs`` Gaussian directions ``e``; the candidates are the networks with
   weights ``round(m + sigma e)`` and ``round(m - sigma e)`` (clipped to +-127), every one of them
   run for the same ``episodes`` greedy episodes (common env seeds, a fresh set per iteration);
3. the mean returns are replaced by their centred ranks; the estimate
   ``sum (rank+ - rank-) e / (pairs sigma)`` drives an Adam ascent step of ``m`` (step size
   ``lr``, in units of one weight step);
4. every ``select_every`` iterations the network ``round(m)`` runs on a fixed selection set of
   ``select_episodes`` other episodes, and the best one seen (the input included) is returned.

``sigma`` and ``lr`` are in units of one integer weight step. Thresholds, betas and the
quantisation scale are left as they are.

Env seeds: each iteration's candidates play a fresh block of consecutive env seeds drawn (from
``seed``) in ``CANDIDATE_SEED_BASE .. CANDIDATE_SEED_BASE + 10**9``; the selection set is
``SELECTION_SEED_BASE + seed x 10**6 + e``. Both are
away from the seeds that training (below 3 x 10**9), the test suite's reward floors (3 x 10**9) and
the documented evaluation protocol (4 x 10**9) use. Every episode's encoding keys are the ones
:func:`~dsqn_sdk.runner.run_model` gives an episode with that env seed, so a selection mean equals
``run_model(model, backend, episodes=select_episodes, seed=SELECTION_SEED_BASE + seed x 10**6)``.

Each candidate runs on its own backend instance (``infer_batch`` once per control step for its
live episodes): cheap on the emulator and the torch backend; on SpiNNaker2 every call is a chip run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
from pydantic import Field

from .backend import Backend
from .format import QSNNModel, TuningRecord, utc_now
from .format.report import ReportModel
from .registry import get_backend
from .runner import resolve_model
from .runner.lockstep import lockstep_episodes

CANDIDATE_SEED_BASE = 5_000_000_000
SELECTION_SEED_BASE = 6_000_000_000
WEIGHT_LIMIT = 127
"""the format's int8 weight range is -127..127"""


class FinetuneInputError(ValueError):
    """A fine-tuning request that cannot run (bad layer, non-positive step sizes, too few episodes)."""


@dataclasses.dataclass(frozen=True)
class FinetuneSettings:
    """What :func:`finetune_weights` does; ``sigma`` and ``lr`` are in integer weight steps."""

    layers: tuple[int, ...] | None = None
    """layers whose weights move (default: the hidden layers, not the readout)"""
    iterations: int = 40
    pairs: int = 16
    """antithetic pairs per iteration (2 x pairs candidates)"""
    episodes: int = 100
    """episodes per candidate per iteration"""
    sigma: float = 0.4
    lr: float = 0.1
    select_every: int = 5
    select_episodes: int = 200
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class Selection:
    """The selection set's mean return of the network of one iteration (0: the input)."""

    iteration: int
    mean_return: float


@dataclasses.dataclass(frozen=True)
class FinetuneResult:
    model: QSNNModel
    """the best network on the selection set (the input itself if nothing beat it), its tuning
    history extended by ``record``"""
    selections: list[Selection]
    chosen: Selection
    record: TuningRecord


def check_settings(model: QSNNModel, settings: FinetuneSettings) -> tuple[int, ...]:
    """The layers to move; raise :class:`FinetuneInputError` naming the problem if the settings cannot run."""
    n = len(model.layers)
    layers = settings.layers if settings.layers is not None else tuple(
        k for k, layer in enumerate(model.layers) if layer.meta.spiking)
    if not layers:
        raise FinetuneInputError("no layer to fine-tune")
    for k in layers:
        if not 0 <= k < n:
            raise FinetuneInputError(f"layer {k} is not a layer of this model (it has layers 0..{n - 1})")
    if len(set(layers)) != len(layers):
        raise FinetuneInputError(f"layers given twice: {', '.join(map(str, layers))}")
    for name in ("iterations", "pairs", "episodes", "select_every", "select_episodes"):
        if getattr(settings, name) < 1:
            raise FinetuneInputError(f"{name.replace('_', ' ')} must be >= 1, got {getattr(settings, name)}")
    for name in ("sigma", "lr"):
        value = getattr(settings, name)
        if not (np.isfinite(value) and value > 0):
            raise FinetuneInputError(f"{name} must be a finite number > 0 (in integer weight steps), got {value:g}")
    if settings.seed < 0:
        raise FinetuneInputError(f"seed must be >= 0, got {settings.seed}")
    return tuple(layers)


def with_weights(model: QSNNModel, weights: dict[int, np.ndarray]) -> QSNNModel:
    """A copy of ``model`` whose layers ``k`` in ``weights`` have those int8 weights."""
    layers = list(model.layers)
    for k, w in weights.items():
        layers[k] = dataclasses.replace(layers[k], weight=w)
    return dataclasses.replace(model, layers=layers, metadata=model.metadata.model_copy(deep=True))


def deployed(master: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
    """The int8 weights of float master copies: rounded to the nearest integer, clipped to +-127."""
    return {k: np.clip(np.rint(m), -WEIGHT_LIMIT, WEIGHT_LIMIT).astype(np.int8) for k, m in master.items()}


def lockstep_returns(models: Sequence[QSNNModel], backends: Sequence[Backend], *, episodes: int, seed: int
                     ) -> np.ndarray:
    """Greedy returns (len(models), episodes): model c plays episode e on ``backends[c]`` with env seed
    ``seed + e`` and the encoding keys (seed, e, step), as :func:`run_model` would; all stepped together."""
    for model, backend in zip(models, backends):
        backend.prepare(model)

    def choose(idx: np.ndarray, rasters: np.ndarray) -> np.ndarray:
        actions = np.empty(len(idx), dtype=np.int64)
        owner = idx // episodes   # slot c x episodes + e is model c's episode e
        for c in np.unique(owner).tolist():
            mine = owner == c
            actions[mine] = backends[c].infer_batch(rasters[mine]).actions
        return actions

    episode_of = np.tile(np.arange(episodes, dtype=np.int64), len(models))
    return lockstep_episodes(models[0], episode_of, seed, choose).reshape(len(models), episodes)


def centred_ranks(values: np.ndarray) -> np.ndarray:
    """Ranks of ``values`` mapped to [-0.5, 0.5] (ties broken by position)."""
    ranks = np.empty(len(values))
    ranks[np.argsort(values, kind="stable")] = np.arange(len(values))
    return ranks / max(len(values) - 1, 1) - 0.5


@dataclasses.dataclass
class _Adam:
    """Adam ascent on one array (Kingma and Ba 2015; beta1 0.9, beta2 0.999)."""

    lr: float
    m: np.ndarray
    v: np.ndarray
    t: int = 0

    def step(self, x: np.ndarray, gradient: np.ndarray) -> np.ndarray:
        self.t += 1
        self.m = 0.9 * self.m + 0.1 * gradient
        self.v = 0.999 * self.v + 0.001 * gradient * gradient
        m_hat = self.m / (1 - 0.9 ** self.t)
        v_hat = self.v / (1 - 0.999 ** self.t)
        return x + self.lr * m_hat / (np.sqrt(v_hat) + 1e-8)


def selection_seed(seed: int) -> int:
    """The first env seed of the selection set of a run with ``seed``."""
    return SELECTION_SEED_BASE + seed * 10**6


def finetune_weights(model: QSNNModel | str, backend: str = "emulator", settings: FinetuneSettings = FinetuneSettings(),
                     *, backend_options: dict[str, object] | None = None,
                     on_iteration: Callable[[int, np.ndarray], None] | None = None,
                     on_selection: Callable[[Selection], None] | None = None) -> FinetuneResult:
    """Fine-tune the weights of ``model`` in closed loop on ``backend`` (module docstring).

    ``model`` is a :class:`QSNNModel`, a .qsnn path or a shipped name. ``on_iteration(i, means)`` gets
    each iteration's candidate mean returns; ``on_selection`` each selection-set evaluation.
    """
    model, _ = resolve_model(model)
    layers = check_settings(model, settings)
    search = _Search(model, settings, {k: model.layers[k].weight.astype(np.float32) for k in layers})
    backends = [get_backend(backend, **(backend_options or {})) for _ in range(2 * settings.pairs)]
    try:
        best = search.select(model, 0, backends[0])
        best_model, selections = model, [best]
        if on_selection is not None:
            on_selection(best)
        for i in range(1, settings.iterations + 1):
            means = search.step(backends)
            if on_iteration is not None:
                on_iteration(i, means)
            if i % settings.select_every == 0 or i == settings.iterations:
                current = search.network()
                selections.append(search.select(current, i, backends[0]))
                if on_selection is not None:
                    on_selection(selections[-1])
                if selections[-1].mean_return > best.mean_return:
                    best, best_model = selections[-1], current
    finally:
        for be in backends:
            be.close()
    record = _record(layers, selections, best, backend=backends[0].name, settings=settings)
    best_model = dataclasses.replace(best_model, metadata=best_model.metadata.model_copy(deep=True))
    best_model.metadata.provenance.tuning = [*model.metadata.provenance.tuning, record]
    return FinetuneResult(model=best_model, selections=selections, chosen=best, record=record)


class _Search:
    """The float master copies of the moving layers' weights, their optimisers and the random stream."""

    def __init__(self, model: QSNNModel, settings: FinetuneSettings, master: dict[int, np.ndarray]):
        self.model, self.settings, self.master = model, settings, master
        self.adams = {k: _Adam(settings.lr, np.zeros_like(m), np.zeros_like(m)) for k, m in master.items()}
        self.rng = np.random.default_rng(settings.seed)

    def network(self, offsets: dict[int, np.ndarray] | None = None) -> QSNNModel:
        """The model with the deployed weights of master (+ offsets)."""
        moved = self.master if offsets is None else {k: m + offsets[k] for k, m in self.master.items()}
        return with_weights(self.model, deployed(moved))

    def step(self, backends: Sequence[Backend]) -> np.ndarray:
        """One iteration: 2 x pairs candidates on common fresh episodes, then an Adam step of the master
        copies along the rank-weighted directions; returns the candidates' mean returns."""
        s = self.settings
        directions = [{k: self.rng.standard_normal(m.shape).astype(np.float32) for k, m in self.master.items()}
                      for _ in range(s.pairs)]
        candidates = [self.network({k: sign * s.sigma * d[k] for k in d}) for d in directions for sign in (1.0, -1.0)]
        first_seed = CANDIDATE_SEED_BASE + int(self.rng.integers(0, 10**9 - s.episodes))
        means = lockstep_returns(candidates, backends, episodes=s.episodes, seed=first_seed).mean(axis=1)
        ranks = centred_ranks(means)
        weights = (ranks[0::2] - ranks[1::2]) / (s.pairs * s.sigma)
        for k, adam in self.adams.items():
            self.master[k] = adam.step(self.master[k], sum(w * d[k] for w, d in zip(weights, directions)))
        return means

    def select(self, network: QSNNModel, iteration: int, backend: Backend) -> Selection:
        """``network``'s mean return over the selection set."""
        s = self.settings
        returns = lockstep_returns([network], [backend], episodes=s.select_episodes, seed=selection_seed(s.seed))
        return Selection(iteration, float(returns.mean()))


def _record(layers: tuple[int, ...], selections: list[Selection], best: Selection, *, backend: str,
            settings: FinetuneSettings) -> TuningRecord:
    s = settings
    return TuningRecord(
        parameter="weights_es." + ",".join(map(str, layers)), values=[float(x.iteration) for x in selections],
        backend=backend, metric="mean_return", results=[x.mean_return for x in selections],
        chosen=float(best.iteration), created_utc=utc_now(),
        note=f"evolution strategy on the int8 weights of layers {', '.join(map(str, layers))}: iteration -> mean "
             f"return of its network over {s.select_episodes} selection episodes (env seeds {selection_seed(s.seed)}..); "
             f"{s.pairs} antithetic pairs x {s.episodes} episodes per iteration, sigma {s.sigma:g}, lr {s.lr:g}, "
             f"seed {s.seed}; iteration 0 is the input")


# ----------------------------------------------------------------------------- qsnn finetune --json
class FinetuneSelection(ReportModel):
    iteration: int = Field(description="evolution-strategy iteration (0: the input)")
    mean_return: float = Field(description="mean return of that iteration's network over the selection set")


class FinetuneReport(ReportModel):
    """``qsnn finetune --json``."""

    model: str
    output: str
    backend: str
    selections: list[FinetuneSelection]
    chosen_iteration: int = Field(description="the iteration whose network was written (0: no iteration beat "
                                              "the input)")
    input_mean_return: float
    chosen_mean_return: float = Field(description="on the selection set, which took part in the choice: "
                                                  "optimistic; evaluate on fresh seeds with qsnn run")
    record: TuningRecord = Field(description="the run, as stored in /provenance@tuning_json")
