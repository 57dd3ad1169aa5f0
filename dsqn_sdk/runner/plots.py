"""Figures of a recorded run: the paper's two kinds, as matplotlib Figures.

* ``output_voltage``: the readout over the episode, tick by tick, drawn so that the decision shows.
  With two actions the panel plots the *difference* of the two readout membranes (action 1 minus
  action 0; above zero the network prefers action 1); with more actions each readout is centred on
  the mean of all readouts at that tick, so the largest curve is the preferred action whatever the
  common offset (Acrobot's readouts share a large negative drift). The chosen action is marked at
  each step's decision tick, a zoomed panel shows the first steps tick by tick, and a strip shows the
  chosen action over the episode.
* ``spike_activity``: one column per layer (input, hidden 1, ...): spikes per environment step
  (top) and a rate map, spikes per neuron per step with neurons sorted by activity (bottom), which
  stays readable at 256 neurons where a tick raster is a solid block.

:func:`plot_run` returns both figures and, given a folder, saves them (PNG at 200 dpi plus SVG by
default; see :mod:`dsqn_sdk.figures`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..figures import DEFAULT_FORMATS, FIGURE_FORMATS, PALETTE, figure_style, save_figure
from .traces import EpisodeTrace, RunTraces

ZOOM_STEPS = 20
"""the zoomed voltage panel shows this many steps"""
FIGURE_NAMES = ("output_voltage", "spike_activity")


def decision_signal(trace: np.ndarray) -> tuple[np.ndarray, str]:
    """(signal, axis label) of a readout trace (steps, ticks, n_actions): what the decision reads.

    Two actions: one curve, readout 1 - readout 0. More: every readout minus the mean over actions.
    """
    if trace.shape[-1] == 2:
        return (trace[..., 1] - trace[..., 0])[..., None], "readout 1 - readout 0"
    return trace - trace.mean(axis=-1, keepdims=True), "readout - mean over actions"


def _labels(traces: RunTraces, n_actions: int) -> list[str]:
    labels = traces.attrs.get("action_labels") or []
    return [str(labels[a]) if a < len(labels) else str(a) for a in range(n_actions)]


def _saved(fig, path: str | os.PathLike[str] | None, formats: Iterable[str]):
    if path is not None:
        stem = Path(path)
        save_figure(fig, stem.with_suffix("") if stem.suffix.lstrip(".") in FIGURE_FORMATS else stem, formats)
    return fig


def plot_output_voltage(traces: RunTraces, episode: EpisodeTrace, path: str | os.PathLike[str] | None = None, *,
                        formats: Iterable[str] = DEFAULT_FORMATS):
    """The readout of ``episode`` with its decisions visible (module docstring); returns the Figure.

    With ``path`` (``figs/voltage`` or ``figs/voltage.png``) it is also saved in each of ``formats``.
    """
    trace = np.asarray(episode.output_trace, dtype=np.float64)  # (steps, ticks, n_actions)
    steps, ticks, n_actions = trace.shape
    signal, ylabel = decision_signal(trace)
    tick_ms = traces.tick_s * 1e3
    t = np.arange(steps * ticks) * tick_ms
    flat = signal.reshape(steps * ticks, signal.shape[-1])
    labels = _labels(traces, n_actions)
    actions = np.asarray(episode.action)
    decision_t = (np.arange(steps) * ticks + ticks - 1) * tick_ms
    at_decision = signal[:, -1, :]
    decision_v = at_decision[:, 0] if n_actions == 2 else at_decision[np.arange(steps), actions]
    with figure_style() as plt:
        fig, (ax, ax_zoom, ax_act) = plt.subplots(3, 1, figsize=(7.0, 6.0), height_ratios=[3, 3, 1.1],
                                                  layout="constrained")
        zoom = min(steps, ZOOM_STEPS)
        for axis, end in ((ax, steps), (ax_zoom, zoom)):
            if n_actions == 2:
                axis.plot(t[:end * ticks], flat[:end * ticks, 0], color="0.25", lw=0.8,
                          label=f"{labels[1]} preferred above 0")
                axis.axhline(0.0, color="0.5", lw=0.6, ls="--")
            else:
                for a in range(n_actions):
                    axis.plot(t[:end * ticks], flat[:end * ticks, a], color=PALETTE[a % len(PALETTE)], lw=0.8,
                              label=f"readout {a} ({labels[a]})")
            for a in range(n_actions):
                chosen = actions[:end] == a
                axis.scatter(decision_t[:end][chosen], decision_v[:end][chosen], s=18 if axis is ax_zoom else 8,
                             marker="v", color=PALETTE[a % len(PALETTE)], edgecolor="black", linewidth=0.3,
                             zorder=3, label=f"chose {labels[a]}" if axis is ax else None)
            axis.set_ylabel(ylabel)
        fig.suptitle(f"{traces.attrs.get('env_id', '')} episode {episode.index} (env seed {episode.env_seed}): "
                     f"reward {episode.total_reward:g}, {steps} steps")
        ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=min(6, 2 * n_actions), frameon=False,
                  borderaxespad=0.2)
        ax_zoom.set_title(f"first {zoom} steps, {ticks} ticks each (integer-weight domain); "
                          "triangles: decision tick and chosen action")
        ax_act.step(decision_t, actions, where="post", color="black", lw=0.8)
        ax_act.set_yticks(range(n_actions), labels)
        ax_act.set_ylim(-0.5, n_actions - 0.5)
        ax_act.set_xlim(ax.get_xlim())
        ax_act.set_ylabel("action")
        for axis in (ax_zoom, ax_act):
            axis.set_xlabel("time (ms)")
    return _saved(fig, path, formats)


def rate_map(spikes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(spikes per neuron per step (n, steps) with neurons sorted by total, descending; the order)."""
    counts = (np.asarray(spikes) > 0).sum(axis=1).T  # (n, steps)
    order = np.argsort(-counts.sum(axis=1), kind="stable")
    return counts[order], order


def plot_spike_activity(traces: RunTraces, episode: EpisodeTrace, path: str | os.PathLike[str] | None = None, *,
                        formats: Iterable[str] = DEFAULT_FORMATS):
    """Spikes per step and a sorted rate map per layer (input and every hidden layer); returns the Figure.

    With ``path`` it is also saved in each of ``formats``, as :func:`plot_output_voltage`.
    """
    layers = episode.stacked_spikes()  # each (steps, ticks, n)
    names = traces.layer_names[:len(layers)]
    steps = episode.steps
    with figure_style() as plt:
        fig, axes = plt.subplots(2, len(layers), figsize=(3.2 * len(layers), 5.0), squeeze=False,
                                 height_ratios=[1, 2.2], layout="constrained")
        for k, (name, spikes) in enumerate(zip(names, layers)):
            ticks, n = spikes.shape[1], spikes.shape[2]
            counts, _ = rate_map(spikes)
            ax = axes[0, k]
            ax.plot(np.arange(steps), counts.sum(axis=0), color=PALETTE[0])
            ax.set_title(f"{name} ({n} neurons)")
            ax.set_ylabel("spikes per step")
            ax = axes[1, k]
            image = ax.imshow(counts, aspect="auto", interpolation="nearest", cmap="viridis", vmin=0, vmax=ticks,
                              extent=(-0.5, steps - 0.5, n - 0.5, -0.5))
            ax.grid(False)
            ax.set_xlabel("environment step")
            ax.set_ylabel("neuron (sorted by activity)")
            fig.colorbar(image, ax=ax, location="bottom", shrink=0.8, label=f"spikes per step (of {ticks} ticks)")
        fig.suptitle(f"{traces.attrs.get('env_id', '')} episode {episode.index}: spike activity per layer")
    return _saved(fig, path, formats)


def _episode(traces: RunTraces, episode: int | None) -> EpisodeTrace:
    if not traces.episodes:
        raise ValueError("the traces hold no episode")
    if episode is None:
        return traces.episodes[0]
    chosen = next((e for e in traces.episodes if e.index == episode), None)
    if chosen is None:
        raise ValueError(f"episode {episode} is not in the traces "
                         f"(recorded: {', '.join(str(e.index) for e in traces.episodes)})")
    return chosen


def plot_run(traces: RunTraces, out_dir: str | os.PathLike[str] | None = None, *, episode: int | None = None,
             formats: Iterable[str] = DEFAULT_FORMATS) -> dict:
    """Both figures of one episode (default: the first), as ``{"output_voltage": Figure, "spike_activity": Figure}``.

    With ``out_dir``, each is also saved there as ``<name>.<format>`` for every format in ``formats``
    (png, svg, pdf). Close the figures (``matplotlib.pyplot.close(fig)``) when done with them.
    """
    chosen = _episode(traces, episode)
    figures = {"output_voltage": plot_output_voltage(traces, chosen),
               "spike_activity": plot_spike_activity(traces, chosen)}
    if out_dir is not None:
        save_figures(figures, out_dir, formats)
    return figures


def save_figures(figures: dict, out_dir: str | os.PathLike[str], formats: Iterable[str] = DEFAULT_FORMATS
                 ) -> list[Path]:
    """Save ``{name: Figure}`` into ``out_dir`` (created if needed) in each format; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    formats = list(formats)
    return [p for name, fig in figures.items() for p in save_figure(fig, out / name, formats)]
