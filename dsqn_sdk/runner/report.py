"""What a closed-loop run reports: per-episode rows and a summary (pydantic, JSON-stable keys).

The JSON form (``RunReport.model_dump(mode="json")``) is what ``qsnn run --json`` prints; its keys
are stable: ``episodes[].reward``, ``episodes[].steps``, ``summary.mean_reward``,
``summary.latency_s.median``, ``summary.latency_s.p95`` and ``summary.energy_per_inference``
(``value``/``unit``/``kind``) among them.

Energy figures are the backend's own :class:`~dsqn_sdk.energy.EnergyEstimate` objects, aggregated
per method: a figure is *measured*, *modelled* or *unavailable* (value ``None``), never a bare 0.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field

from ..energy import EnergyEstimate
from ..format.report import ReportModel

_KIND_RANK = {"measured": 0, "modelled": 1, "unavailable": 2}


class LatencyStats(ReportModel):
    """Latency of one inference as the backend reports it, in seconds."""

    median: float
    p95: float
    mean: float
    max: float


class SpikeStats(ReportModel):
    """Spikes per inference: mean total, and mean per layer (input first, then each spiking layer)."""

    total: float
    per_layer: list[float]


class DeadlineStats(ReportModel):
    """Real-time pacing: how many control steps missed T_ctrl and by how much."""

    control_interval_s: float
    steps: int
    """control steps paced; with num_envs > 1 one step drives every live environment at once"""
    missed: int
    max_overrun_s: float
    """largest T_inf - T_ctrl over missed steps (0 when none missed)"""
    mean_overrun_s: float
    """mean T_inf - T_ctrl over the missed steps (0 when none missed)"""
    mean_delay_s: float
    """mean artificial delay T_delay = max(0, T_ctrl - T_inf) actually waited"""
    median_period_s: float | None = None
    """median spacing of consecutive step starts: T_ctrl plus the env step and bookkeeping after the
    wait (summary only)"""


class EpisodeReport(ReportModel):
    """One episode: episode i ran with env seed ``seed + i`` and encoding keys (seed, i, step)."""

    index: int
    env_seed: int
    reward: float
    steps: int
    latency_s: LatencyStats
    energy_per_inference: EnergyEstimate
    """the backend's first (primary) energy figure, averaged over the episode's inferences"""
    energy_per_episode: EnergyEstimate
    """the primary figure summed over the episode"""
    energy_per_inference_all: list[EnergyEstimate]
    """one figure per energy method the backend reports, in the backend's order"""
    energy_per_episode_all: list[EnergyEstimate]
    spikes_per_inference: SpikeStats
    deadline: DeadlineStats | None = None


class Summary(ReportModel):
    """Aggregates over every episode."""

    episodes: int
    mean_reward: float
    std_reward: float
    """population standard deviation (ddof=0) over episodes"""
    min_reward: float
    max_reward: float
    total_steps: int
    latency_s: LatencyStats
    energy_per_inference: EnergyEstimate
    """the backend's first (primary) energy figure, averaged over all inferences"""
    energy_per_episode: EnergyEstimate
    energy_per_inference_all: list[EnergyEstimate]
    spikes_per_inference: SpikeStats
    deadline: DeadlineStats | None = None
    wall_time_s: float
    env_steps_per_s: float


class ModelInfo(ReportModel):
    """Which model ran."""

    path: str | None
    model_name: str | None
    content_sha256: str | None
    env_id: str
    """the task named in the file"""
    T_sim: int
    tick_s: float
    generator: str
    layer_sizes: list[int]


class RunReport(ReportModel):
    """Everything ``run_model`` measured; ``qsnn run --json`` prints exactly this."""

    model: ModelInfo
    env_id: str
    """the environment actually run (differs from model.env_id only when forced)"""
    backend: str
    seed: int
    num_envs: int
    realtime: bool
    latency_basis: str = Field(description="'per-inference' (infer) or 'batch-amortised' (infer_batch / B)")
    record: str | None = None
    video: str | None = None
    """the .mp4 of the first episode (``render=``), if one was made"""
    warnings: list[str] = Field(default_factory=list)
    episodes: list[EpisodeReport]
    summary: Summary
    backend_runs: dict[str, float] | None = Field(
        default=None, description="the backend's own figures about its runs (Backend.run_summary), e.g. "
                                  "chip runs, measured host time and chip time on SpiNNaker2")

    def to_json_dict(self) -> dict:
        """The JSON document, with stable keys."""
        return self.model_dump(mode="json")


# ----------------------------------------------------------------------------- aggregation helpers


def _quantile_of_sorted(s: np.ndarray, q: float) -> float:
    """The q-quantile (0 <= q <= 1) of the sorted, non-empty ``s``, interpolated linearly between the two
    closest ranks (numpy.quantile's default method)."""
    position = q * (s.size - 1)
    lo = int(position)
    hi = min(lo + 1, s.size - 1)
    return float(s[lo] + (s[hi] - s[lo]) * (position - lo))


def latency_stats(latencies: Sequence[float]) -> LatencyStats:
    """Median / p95 / mean / max of per-inference latencies.

    One sort serves both quantiles: a few microseconds for an episode's latencies, where numpy.median and
    numpy.percentile take about 140 µs together, which a run making a report per finished episode (a
    progress display) pays in its loop.
    """
    s = np.sort(np.asarray(latencies, dtype=np.float64))
    if s.size == 0:
        return LatencyStats(median=0.0, p95=0.0, mean=0.0, max=0.0)
    return LatencyStats(median=_quantile_of_sorted(s, 0.5), p95=_quantile_of_sorted(s, 0.95), mean=float(s.mean()),
                        max=float(s[-1]))


def spike_stats(spikes_per_layer: Sequence[Sequence[int]]) -> SpikeStats:
    """Mean spikes per inference from one ``OpCounts.spikes_per_layer`` list per inference."""
    if not spikes_per_layer:
        return SpikeStats(total=0.0, per_layer=[])
    a = np.asarray(spikes_per_layer, dtype=np.float64)
    per_layer = a.mean(axis=0)
    return SpikeStats(total=float(per_layer.sum()), per_layer=[float(v) for v in per_layer])


def spike_stats_from_total(total: Sequence[float], inferences: int) -> SpikeStats:
    """Mean spikes per inference from the per-layer totals over ``inferences`` inferences."""
    if inferences == 0:
        return SpikeStats(total=0.0, per_layer=[])
    per_layer = np.asarray(total, dtype=np.float64) / inferences
    return SpikeStats(total=float(per_layer.sum()), per_layer=[float(v) for v in per_layer])


def _weakest_kind(kinds: Sequence[str]) -> str:
    return max(kinds, key=lambda k: _KIND_RANK[k])


class EnergyTally:
    """Running per-method energy sums over inferences (one :meth:`add` per inference).

    A method that lacks a value at any inference, or is missing from one, comes out unavailable with
    the reason; if the backend reports no estimate at all, one unavailable figure says so. The kind
    of a method is the weakest seen (unavailable > modelled > measured).

    Adding is cheap: estimates are kept as given and summed when figures are asked for (or every
    ``FLUSH_EVERY`` additions). A backend whose energy sequence type has a classmethod
    ``sum_figures(items, weights)`` (the figures of the weighted sum of those inferences, one per method in
    the usual order) is summed without building every inference's figures.
    """

    FLUSH_EVERY = 8192

    def __init__(self) -> None:
        self.inferences = 0
        self._methods: dict[str, list] = {}   # method -> [first estimate, total, count, reason, kind]
        self._items: list[Sequence[EnergyEstimate]] = []   # not yet summed: each inference's figures
        self._weights: list[float] = []

    def add(self, estimates: Sequence[EnergyEstimate], weight: float = 1.0) -> None:
        """One inference's figures, each value scaled by ``weight`` (one item's share of a batch)."""
        self.inferences += 1
        self._items.append(estimates)
        self._weights.append(weight)
        if len(self._items) >= self.FLUSH_EVERY:
            self._flush()

    def add_many(self, estimates: Sequence[Sequence[EnergyEstimate]], weights: Sequence[float]) -> None:
        """One inference per entry (as :meth:`add` for each)."""
        self.inferences += len(estimates)
        self._items.extend(estimates)
        self._weights.extend(weights)
        if len(self._items) >= self.FLUSH_EVERY:
            self._flush()

    def _flush(self) -> None:
        items, weights = self._items, self._weights
        self._items, self._weights = [], []
        i = 0
        while i < len(items):   # runs of one summable type at once, anything else one by one
            kind = type(items[i])
            summed = getattr(kind, "sum_figures", None)
            j = i + 1
            if summed is not None:
                while j < len(items) and type(items[j]) is kind:
                    j += 1
                self._tally(summed(items[i:j], weights[i:j]), j - i)
            else:
                w = weights[i]
                self._tally([e if e.value is None or w == 1.0 else e.model_copy(update={"value": e.value * w})
                             for e in items[i]], 1)
            i = j

    def _tally(self, estimates: Sequence[EnergyEstimate], count: int) -> None:
        for e in estimates:
            acc = self._methods.get(e.method)
            if acc is None:
                acc = self._methods[e.method] = [e, 0.0, 0, None, e.kind]
            if e.value is None:
                acc[3] = acc[3] or e.source
            else:
                acc[1] += e.value
            acc[2] += count
            if _KIND_RANK[e.kind] > _KIND_RANK[acc[4]]:
                acc[4] = e.kind

    def merge(self, other: "EnergyTally") -> None:
        """Add ``other``'s inferences to this tally."""
        other._flush()
        self._flush()
        self.inferences += other.inferences
        for method, (first, total, count, reason, kind) in other._methods.items():
            acc = self._methods.get(method)
            if acc is None:
                self._methods[method] = [first, total, count, reason, kind]
                continue
            acc[1] += total
            acc[2] += count
            acc[3] = acc[3] or reason
            if _KIND_RANK[kind] > _KIND_RANK[acc[4]]:
                acc[4] = kind

    def figures(self, backend: str) -> tuple[list[EnergyEstimate], list[EnergyEstimate]]:
        """(per-inference means, totals), one figure per method in the backend's order."""
        self._flush()
        if not self._methods:
            none = EnergyEstimate.unavailable("none", f"backend '{backend}' reports no energy estimate")
            return [none], [none]
        means, totals = [], []
        n = self.inferences
        for method, (first, total, count, reason, kind) in self._methods.items():
            if count != n or reason is not None or kind == "unavailable":
                un = EnergyEstimate.unavailable(method, reason or "not reported for every inference")
                means.append(un)
                totals.append(un)
                continue
            common = dict(unit=first.unit, kind=kind, method=method, source=first.source,
                          uncertainty=first.uncertainty)
            means.append(EnergyEstimate(value=total / n if n else 0.0, **common))
            totals.append(EnergyEstimate(value=total, **common))
        return means, totals


def deadline_stats(control_interval_s: float, inference_times: Sequence[float],
                   delays: Sequence[float], starts: Sequence[float] | None = None) -> DeadlineStats:
    """Deadline figures from each step's measured T_inf and the delay waited after it."""
    t = np.asarray(inference_times, dtype=np.float64)
    over = t - control_interval_s
    missed = over[over > 0]
    return DeadlineStats(
        control_interval_s=control_interval_s, steps=int(t.size), missed=int(missed.size),
        max_overrun_s=float(missed.max()) if missed.size else 0.0,
        mean_overrun_s=float(missed.mean()) if missed.size else 0.0,
        mean_delay_s=float(np.mean(delays)) if len(delays) else 0.0,
        median_period_s=float(np.median(np.diff(starts))) if starts is not None and len(starts) > 1 else None)


def summarise(episodes: Sequence[EpisodeReport], *, latencies: Sequence[float],
              energy: EnergyTally, spikes: SpikeStats,
              deadline: DeadlineStats | None, backend: str, wall_time_s: float) -> Summary:
    """The summary over every episode (latency and energy over every inference of the run)."""
    rewards = np.asarray([e.reward for e in episodes], dtype=np.float64)
    total_steps = int(sum(e.steps for e in episodes))
    per_inf, totals = energy.figures(backend)
    primary, primary_total = per_inf[0], totals[0]
    if primary_total.value is not None and episodes:
        per_episode = primary_total.model_copy(update={"value": primary_total.value / len(episodes)})
    else:
        per_episode = primary_total
    return Summary(
        episodes=len(episodes), mean_reward=float(rewards.mean()) if rewards.size else 0.0,
        std_reward=float(rewards.std()) if rewards.size else 0.0,
        min_reward=float(rewards.min()) if rewards.size else 0.0,
        max_reward=float(rewards.max()) if rewards.size else 0.0,
        total_steps=total_steps, latency_s=latency_stats(latencies), energy_per_inference=primary,
        energy_per_episode=per_episode, energy_per_inference_all=per_inf, spikes_per_inference=spikes,
        deadline=deadline, wall_time_s=wall_time_s,
        env_steps_per_s=total_steps / wall_time_s if wall_time_s > 0 else 0.0)


class RunAllReport(ReportModel):
    """``qsnn run --json`` without a MODEL: every shipped model."""

    runs: list[RunReport]
