"""PNG figures of a recorded run (matplotlib, Agg): the paper's two kinds of figure.

* ``output_voltage.png``: readout membrane potential of every action neuron over the episode,
  tick by tick (whole episode, and zoomed on its first steps), with the action chosen at each step
  marked at its decision tick, and the chosen action as a step line below.
* ``spike_activity.png``: one column per layer (input, hidden 1, hidden 2, ...): spike count per
  environment step over the episode (top) and the spike raster, neuron x time (bottom).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..atomic_write import write_via_buffer
from .traces import EpisodeTrace, RunTraces

RASTER_MAX_STEPS = 50
"""the raster shows at most this many steps, so single spikes stay visible"""
ZOOM_STEPS = 20
"""the zoomed voltage panel shows this many steps"""


def _pyplot():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    return write_via_buffer(path, lambda buffer: fig.savefig(buffer, format="png", dpi=110))


def plot_output_voltage(traces: RunTraces, episode: EpisodeTrace, path: Path) -> Path:
    """Readout membrane over the episode with each step's chosen action marked.

    Panels: the whole episode; the first :data:`ZOOM_STEPS` steps, where single ticks show; the
    chosen action over the episode.
    """
    plt = _pyplot()
    trace = np.asarray(episode.output_trace, dtype=np.float64)  # (steps, ticks, n_actions)
    steps, ticks, n_actions = trace.shape
    tick_ms = traces.tick_s * 1e3
    t = np.arange(steps * ticks) * tick_ms
    flat = trace.reshape(steps * ticks, n_actions)
    labels = list(traces.attrs.get("action_labels") or range(n_actions))
    actions = np.asarray(episode.action)
    decision_t = (np.arange(steps) * ticks + ticks - 1) * tick_ms
    decision_v = trace[np.arange(steps), -1, actions]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, (ax, ax_zoom, ax_act) = plt.subplots(3, 1, figsize=(10, 8), height_ratios=[3, 3, 1.2])
    zoom = min(steps, ZOOM_STEPS)
    for axis, end in ((ax, steps), (ax_zoom, zoom)):
        for a in range(n_actions):
            axis.plot(t[:end * ticks], flat[:end * ticks, a], lw=0.9 if axis is ax_zoom else 0.6,
                      color=colours[a % len(colours)], label=f"output {a} ({labels[a]})")
        for a in range(n_actions):
            sel = actions[:end] == a
            axis.scatter(decision_t[:end][sel], decision_v[:end][sel], s=16 if axis is ax_zoom else 8, marker="v",
                         color=colours[a % len(colours)], edgecolor="black", linewidth=0.4, zorder=3)
        axis.set_ylabel("readout membrane")
        axis.grid(alpha=0.3)
    ax.set_title(f"{traces.attrs.get('env_id', '')} episode {episode.index} (env seed {episode.env_seed}): "
                 f"reward {episode.total_reward:g}, {steps} steps; triangles = chosen action at its decision tick")
    ax.legend(loc="upper right", fontsize=8)
    ax_zoom.set_title(f"first {zoom} steps ({ticks} ticks each; integer-weight domain)", fontsize=9)
    ax_zoom.set_xlabel("time (ms)")
    ax_act.step(decision_t, actions, where="post", color="black", lw=0.8)
    ax_act.set_yticks(range(n_actions), [str(lbl) for lbl in labels], fontsize=8)
    ax_act.set_ylim(-0.5, n_actions - 0.5)
    ax_act.set_xlim(ax.get_xlim())
    ax_act.set_ylabel("action")
    ax_act.set_xlabel("time (ms)")
    fig.tight_layout()
    out = _save(fig, path)
    plt.close(fig)
    return out


def plot_spike_activity(traces: RunTraces, episode: EpisodeTrace, path: Path) -> Path:
    """Spike counts per step and spike rasters for the input and every hidden layer."""
    plt = _pyplot()
    layers = episode.stacked_spikes()  # each (steps, ticks, n)
    names = traces.layer_names[:len(layers)]
    steps = episode.steps
    tick_ms = traces.tick_s * 1e3
    fig, axes = plt.subplots(2, len(layers), figsize=(4.2 * len(layers), 6.5), squeeze=False)
    for k, (name, spikes) in enumerate(zip(names, layers)):
        s = np.asarray(spikes, dtype=np.float64)
        ticks, n = s.shape[1], s.shape[2]
        counts = (s > 0).sum(axis=(1, 2))
        ax = axes[0, k]
        ax.plot(np.arange(steps), counts, lw=1.0, color="tab:blue")
        ax.set_title(f"{name} ({n} neurons)")
        ax.set_xlabel("environment step")
        ax.set_ylabel("spikes per step")
        ax.grid(alpha=0.3)
        shown = min(steps, RASTER_MAX_STEPS)
        window = s[:shown].reshape(shown * ticks, n)
        tt, nn = np.nonzero(window > 0)
        ax = axes[1, k]
        ax.scatter(tt * tick_ms, nn, s=2.5, marker="|", color="black", linewidths=0.6)
        ax.set_xlim(0, shown * ticks * tick_ms)
        ax.set_ylim(-0.5, n - 0.5)
        ax.set_xlabel(f"time (ms), first {shown} steps")
        ax.set_ylabel("neuron")
    fig.suptitle(f"{traces.attrs.get('env_id', '')} episode {episode.index}: spike activity per layer")
    fig.tight_layout()
    out = _save(fig, path)
    plt.close(fig)
    return out


def plot_run(traces: RunTraces, out_dir: str | os.PathLike[str], *, episode: int | None = None) -> list[Path]:
    """Write output_voltage.png and spike_activity.png for one episode (default: the first) to ``out_dir``."""
    if not traces.episodes:
        raise ValueError("the traces hold no episode")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    chosen = traces.episodes[0] if episode is None else next(
        (e for e in traces.episodes if e.index == episode), None)
    if chosen is None:
        raise ValueError(f"episode {episode} is not in the traces "
                         f"(recorded: {', '.join(str(e.index) for e in traces.episodes)})")
    return [plot_output_voltage(traces, chosen, out / "output_voltage.png"),
            plot_spike_activity(traces, chosen, out / "spike_activity.png")]
