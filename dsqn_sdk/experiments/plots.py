"""PNG figures of experiments (matplotlib, Agg), each written atomically into a folder."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from ..atomic_write import check_writable_folder, write_via_buffer


def _pyplot():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    write_via_buffer(path, lambda buffer: fig.savefig(buffer, format="png", dpi=110))
    _pyplot().close(fig)
    return path


def plot_sweep(result, folder: str | os.PathLike[str]) -> list[Path]:
    """``sweep_reward.png`` (reward vs lambda, error bars = std over episodes, one line per max mode, rounding
    and tuning) and ``sweep_clipping.png`` (clipped fraction per layer vs lambda, one panel per max mode)."""
    plt = _pyplot()
    out = check_writable_folder(folder)
    ok = [p for p in result.points if p.status == "ok"]
    groups: dict[tuple[str, str, bool], list] = {}
    for p in ok:
        groups.setdefault((p.max_mode, p.rounding, p.tuned), []).append(p)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for (mode, rounding, tuned), pts in groups.items():
        pts = sorted(pts, key=lambda p: p.lam)
        ax.errorbar([p.lam for p in pts], [p.reward_mean for p in pts], yerr=[p.reward_std for p in pts],
                    marker="o", capsize=3, label=f"{mode} max, {rounding}" + (", tuned" if tuned else ""))
    lams = sorted({p.lam for p in ok})
    ax.set_xscale("log", base=2)
    ax.set_xticks(lams, [f"{v:g}" for v in lams])
    ax.set_xlabel("lambda (weight spread factor)")
    ax.set_ylabel(f"reward, mean +- std over {result.episodes} episodes")
    ax.set_title(f"{result.checkpoint} on {result.backend}: reward vs lambda")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths = [_save(fig, out / "sweep_reward.png")]

    modes = sorted({p.max_mode for p in ok})
    fig, axes = plt.subplots(1, max(len(modes), 1), figsize=(5.2 * max(len(modes), 1), 4.0), squeeze=False)
    for ax, mode in zip(axes[0], modes):
        pts = sorted((p for p in ok if p.max_mode == mode), key=lambda p: (p.rounding, p.lam))
        first_rounding = pts[0].rounding
        pts = [p for p in pts if p.rounding == first_rounding]
        for k, name in enumerate(pts[0].layers):
            ax.plot([p.lam for p in pts], [100 * p.clipped_fraction[k] for p in pts], marker="o", label=name)
        ax.set_xscale("log", base=2)
        ax.set_xticks(lams, [f"{v:g}" for v in lams])
        ax.set_xlabel("lambda")
        ax.set_ylabel("weights clipped (%)")
        ax.set_title(f"{mode} max, {first_rounding} rounding")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(_save(fig, out / "sweep_clipping.png"))
    return paths


def plot_bars(folder: str | os.PathLike[str], name: str, title: str, labels: Sequence[str],
              values: Sequence[float | None], unit: str, texts: Sequence[str], log: bool = True) -> Path:
    """One bar per label (log scale), with its text (value and label, or 'unavailable') written on it."""
    plt = _pyplot()
    out = check_writable_folder(folder)
    fig, ax = plt.subplots(figsize=(1.6 + 1.8 * len(labels), 4.2))
    known = [v for v in values if v is not None and v > 0]
    floor = min(known) / 5 if known else 1.0
    heights = [v if v is not None and v > 0 else floor for v in values]
    colours = ["#4c72b0" if v is not None and v > 0 else "#cccccc" for v in values]
    ax.bar(range(len(labels)), heights, color=colours)
    if log and known:
        ax.set_yscale("log")
        ax.set_ylim(floor, max(known) * 20)
    for i, (height, text) in enumerate(zip(heights, texts)):
        ax.text(i, height, text, ha="center", va="bottom", fontsize=7)
    ax.set_xticks(range(len(labels)), labels)
    ax.set_ylabel(unit)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, out / f"{name}.png")


def plot_tuning(records, folder: str | os.PathLike[str], title: str = "") -> Path:
    """``tuning.png``: one panel per stage (layer), mean return per threshold scale, the chosen bar marked."""
    plt = _pyplot()
    out = check_writable_folder(folder)
    fig, axes = plt.subplots(1, max(len(records), 1), figsize=(4.6 * max(len(records), 1), 3.8), squeeze=False)
    for ax, rec in zip(axes[0], records):
        colours = ["#dd8452" if v == rec.chosen else "#4c72b0" for v in rec.values]
        ax.bar([f"{v:g}" for v in rec.values], rec.results, color=colours)
        for i, r in enumerate(rec.results):
            ax.text(i, r, f"{r:.0f}", ha="center", va="bottom", fontsize=7)
        ax.set_xlabel(f"{rec.parameter} (chosen x{rec.chosen:g})")
        ax.set_ylabel("mean return")
        ax.tick_params(axis="x", labelsize=7)
    fig.suptitle(title or "threshold tuning per stage", fontsize=10)
    fig.tight_layout()
    return _save(fig, out / "tuning.png")
