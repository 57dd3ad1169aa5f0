"""The bench report: one row per backend, every figure labelled, ratios between backends, renderings."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel

from ..experiments.jobs import canonical_json
from ..experiments.tables import Table
from ..units import si as si_value

Kind = Literal["measured", "modelled", "unavailable"]


class Figure(BaseModel):
    """A value with its unit and provenance; ``value`` is None exactly when ``kind`` is 'unavailable'."""

    value: float | None
    unit: str
    kind: Kind
    method: str
    source: str
    uncertainty: float | None = None


class LatencyFigures(BaseModel):
    """Latency per inference (after ``warmup`` untimed inferences) and per episode."""

    per_inference_median: Figure
    per_inference_p95: Figure
    per_episode: Figure
    """mean over episodes of the summed per-inference latencies (compute only, no env step)"""
    inferences: int
    warmup: int
    modelled_per_inference: Figure | None = None
    """the device's own time where a model gives it (SpiNNaker2: host round trip + T_sim x tick)"""


class EnergyFigures(BaseModel):
    """One way of getting energy: per inference, per episode (x mean steps) and the mean power."""

    per_inference: Figure
    per_episode: Figure
    power: Figure
    role: str
    """'headline', 'measured', 'host model' or 'reported by the backend'"""


class BenchRow(BaseModel):
    backend: str
    status: Literal["ok", "failed"]
    error: str | None = None
    reward_mean: float | None = None
    reward_std: float | None = None
    rewards: list[float] = []
    steps_mean: float | None = None
    latency: LatencyFigures | None = None
    energy: list[EnergyFigures] = []
    """the headline figure first"""
    provenance: dict[str, Any] = {}
    """everything needed to rerun this row: model hash, backend version, device, threads, load, seeds, settings"""

    @property
    def headline(self) -> EnergyFigures | None:
        return self.energy[0] if self.energy else None


class Ratio(BaseModel):
    metric: str
    backend: str
    reference: str
    value: float | None
    """backend / reference; None where either figure is unavailable"""


class BenchReport(BaseModel):
    model: str
    model_sha256: str
    env_id: str
    episodes: int
    seed: int
    env_seeds: list[int]
    rows: list[BenchRow]
    ratios: list[Ratio]
    machine: dict[str, Any]

    @property
    def failed(self) -> list[BenchRow]:
        return [r for r in self.rows if r.status != "ok"]

    def to_json(self) -> str:
        return canonical_json(self.model_dump()) + "\n"

    def table(self) -> Table:
        headers = ["backend", "reward", "latency/inf (median, p95)", "latency/episode", "energy/inf", "energy/episode",
                   "power", "energy label"]
        rows = []
        for r in self.rows:
            if r.status != "ok":
                rows.append([r.backend, f"failed: {r.error}", "", "", "", "", "", ""])
                continue
            lat, head = r.latency, r.headline
            rows.append([
                r.backend, f"{r.reward_mean:.4g} +- {r.reward_std:.3g}",
                f"{si(lat.per_inference_median)}, {si(lat.per_inference_p95)}", si(lat.per_episode),
                si(head.per_inference), si(head.per_episode), si(head.power),
                f"{head.per_inference.kind}: {head.per_inference.method}"])
        return Table(headers, rows)

    def ratio_table(self) -> Table:
        rows = [[q.metric, f"{q.backend} / {q.reference}", "unavailable" if q.value is None else f"{q.value:.3g}"]
                for q in self.ratios]
        return Table(["metric", "backends", "ratio"], rows)


def si(fig: Figure) -> str:
    """'20 ms', '6.68 mJ' or 'unavailable' (never a bare 0 for an unknown)."""
    return "unavailable" if fig.value is None else si_value(fig.value, fig.unit)


def ratios(rows: list[BenchRow]) -> list[Ratio]:
    """Latency and headline energy per inference of every backend against the first one that ran."""
    ok = [r for r in rows if r.status == "ok"]
    if len(ok) < 2:
        return []
    ref = ok[0]
    out = []
    for r in ok[1:]:
        for metric, a, b in (
                ("latency per inference (median)", r.latency.per_inference_median, ref.latency.per_inference_median),
                ("energy per inference (headline)", r.headline.per_inference, ref.headline.per_inference)):
            value = a.value / b.value if a.value is not None and b.value else None
            out.append(Ratio(metric=metric, backend=r.backend, reference=ref.backend, value=value))
    return out
