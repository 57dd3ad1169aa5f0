"""Bar charts of a bench report: latency and energy per inference per backend, log scale, labelled."""

from __future__ import annotations

import os
from pathlib import Path

from ..experiments.plots import plot_bars
from .report import BenchReport, si


def plot_bench(report: BenchReport, folder: str | os.PathLike[str]) -> list[Path]:
    """``bench_latency.png`` and ``bench_energy.png`` in ``folder``."""
    rows = [r for r in report.rows if r.status == "ok"]
    labels = [r.backend for r in rows]
    lat = [r.latency.per_inference_median for r in rows]
    energy = [r.headline.per_inference for r in rows]
    title = f"{report.model} ({report.env_id}), {report.episodes} episodes"
    return [
        plot_bars(folder, "bench_latency", f"latency per inference (median): {title}", labels,
                  [f.value for f in lat], "s", [f"{si(f)}\n{f.kind}" for f in lat]),
        plot_bars(folder, "bench_energy", f"energy per inference: {title}", labels, [f.value for f in energy], "J",
                  [f"{si(f)}\n{f.kind}\n{_short(f.method)}" for f in energy]),
    ]


def _short(method: str, width: int = 24) -> str:
    return method if len(method) <= width else method[: width - 1] + "..."
