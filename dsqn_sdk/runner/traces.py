"""Per-step traces of a closed-loop run, and their HDF5 file (``qsnn run --record traces.h5``).

File layout (format ``dsqn-trace`` version 1.0; every array is per environment step)::

    /                         attrs: trace_format="dsqn-trace", trace_format_version="1.0",
                                     env_id, backend, seed, T_sim, tick_s (s), layer_sizes (int64),
                                     layer_names (input, hidden_1, ..., output), action_labels,
                                     model_path, model_sha256, n_episodes
    /episodes/<i:06d>         one group per episode i; attrs: episode, env_seed, reward, steps
        observation   float64 (steps, n_obs)             observation given to the encoder
        action        int64   (steps,)                   action decoded and applied
        reward        float64 (steps,)                   reward the environment returned for it
        output        float32 (steps, n_actions)         readout potentials at the final tick
        output_trace  float32 (steps, ticks, n_actions)  readout membrane at every tick
        spikes/input     (steps, ticks, n_in)            input spike trains (uint8; float32 for
                                                         analog 'current' input)
        spikes/hidden_k  uint8 (steps, ticks, n_k)       spikes of spiking layer k (k = 1, 2, ...)

Spike arrays are gzip-compressed. The file is written to a temporary file in the target folder and
renamed over the target, so a crash never leaves a half-written file.
"""

from __future__ import annotations

import io
import os
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from ..atomic_write import check_output_path, write_bytes_atomic
from ..format.safety import ReadLimits, scan_container

TRACE_LIMITS = ReadLimits(max_depth=4, max_dataset_dims=4, max_objects=500_000, max_elements_per_dataset=64 << 20,
                          max_total_elements=256 << 20, max_dataset_bytes=256 << 20, max_total_bytes=1 << 30,
                          max_chunks_per_dataset=1 << 16, max_total_chunks=1 << 20, max_total_attributes=1 << 20)
"""Caps for reading a trace file: traces are larger than models, but bounded all the same."""
MAX_RECORD_MEMORY_BYTES = 384 * 1024 * 1024
"""Cap on the estimated memory of the traces held while a recording run lasts."""


def record_memory_estimate(T_sim: int, layer_sizes: list[int], steps_per_episode: int, episodes_in_flight: int,
                           episodes: int) -> int:
    """Bytes a recording run holds: the traces of the episodes in flight (every layer's spikes, input
    included, and the readout trace over T_sim ticks, as float32) plus the trace file being built (spikes
    as one byte per neuron and tick before compression) for all ``episodes``."""
    neurons = sum(layer_sizes)
    in_flight = (T_sim * neurons * 4 + 64 * len(layer_sizes) + 256) * steps_per_episode * episodes_in_flight
    file = (T_sim * neurons + T_sim * layer_sizes[-1] * 4 + 64) * steps_per_episode * episodes
    return in_flight + file


def check_record_budget(T_sim: int, layer_sizes: list[int], steps_per_episode: int, episodes_in_flight: int,
                        episodes: int) -> None:
    """ValueError, before the run starts, when the traces would not fit :data:`MAX_RECORD_MEMORY_BYTES`."""
    need = record_memory_estimate(T_sim, layer_sizes, steps_per_episode, episodes_in_flight, episodes)
    if need > MAX_RECORD_MEMORY_BYTES:
        raise ValueError(f"recording {episodes} episode(s) of up to {steps_per_episode} steps of a model with T_sim "
                         f"{T_sim} and {sum(layer_sizes)} neurons would hold about {need // 2**20} MiB of traces, "
                         f"over the {MAX_RECORD_MEMORY_BYTES // 2**20} MiB cap: record fewer episodes or "
                         "environments at once (--episodes, --num-envs), or a smaller model")

TRACE_FORMAT = "dsqn-trace"
TRACE_FORMAT_VERSION = "1.0"


def layer_names(n_spiking: int) -> list[str]:
    """Names of the recorded spike layers: input, hidden_1, ..., hidden_n."""
    return ["input"] + [f"hidden_{k}" for k in range(1, n_spiking + 1)]


@dataclass
class EpisodeTrace:
    """Everything recorded over one episode; arrays are stacked over steps."""

    index: int
    env_seed: int
    observation: list[np.ndarray] = field(default_factory=list)
    action: list[int] = field(default_factory=list)
    reward: list[float] = field(default_factory=list)
    output: list[np.ndarray] = field(default_factory=list)
    output_trace: list[np.ndarray] = field(default_factory=list)
    spikes: list[list[np.ndarray]] = field(default_factory=list)
    """per step, one array per layer (input first)"""

    def add_step(self, observation: np.ndarray, action: int, output: np.ndarray,
                 output_trace: np.ndarray | None, spikes: list[np.ndarray] | None) -> None:
        """Record one inference (the reward follows with :meth:`add_reward`)."""
        if output_trace is None or spikes is None:
            raise ValueError("the backend returned no output_trace/spikes although they were requested")
        self.observation.append(np.array(observation, dtype=np.float64))
        self.action.append(int(action))
        # copies: a batched backend's arrays are views into one buffer per batch
        self.output.append(np.array(output, dtype=np.float32))
        self.output_trace.append(np.array(output_trace, dtype=np.float32))
        self.spikes.append([np.array(s) for s in spikes])

    def add_reward(self, reward: float) -> None:
        self.reward.append(float(reward))

    @property
    def steps(self) -> int:
        return len(self.action)

    @property
    def total_reward(self) -> float:
        return float(np.sum(self.reward))

    def stacked_spikes(self) -> list[np.ndarray]:
        """One (steps, ticks, n) array per layer."""
        if not self.spikes:
            return []
        return [np.stack([step[k] for step in self.spikes]) for k in range(len(self.spikes[0]))]


@dataclass
class RunTraces:
    """The traces of a run: file-level attributes and one :class:`EpisodeTrace` per episode."""

    attrs: dict
    episodes: list[EpisodeTrace]

    @property
    def tick_s(self) -> float:
        return float(self.attrs["tick_s"])

    @property
    def layer_names(self) -> list[str]:
        return list(self.attrs["layer_names"])


def _spike_dtype(a: np.ndarray) -> np.dtype:
    return np.dtype(np.uint8) if np.all((a == 0) | (a == 1)) else np.dtype(np.float32)


class TraceWriter:
    """Collects episodes into an in-memory trace file, written atomically on :meth:`commit`.

    Nothing touches the disk before :meth:`commit`, which writes the whole file at once through
    :mod:`dsqn_sdk.atomic_write`: a kill leaves no temporary file, and a full disk is one clean
    ``OSError`` with any existing target untouched. The file's size is bounded before the run by
    :func:`check_record_budget`. :meth:`abort` (or an exception inside a ``with`` block) drops it.
    """

    def __init__(self, path: str | os.PathLike[str], attrs: dict):
        self.path = check_output_path(path)
        self._buffer = io.BytesIO()
        self._names = list(attrs["layer_names"])
        self._count = 0
        self._file = h5py.File(self._buffer, "w")
        self._file.attrs["trace_format"] = TRACE_FORMAT
        self._file.attrs["trace_format_version"] = TRACE_FORMAT_VERSION
        for key, value in attrs.items():
            self._file.attrs[key] = "" if value is None else value
        self._episodes = self._file.create_group("episodes")

    def write_episode(self, ep: EpisodeTrace) -> None:
        """Add one finished episode as /episodes/<index:06d>."""
        g = self._episodes.create_group(f"{ep.index:06d}")
        g.attrs.update(episode=ep.index, env_seed=ep.env_seed, reward=ep.total_reward, steps=ep.steps)
        g.create_dataset("observation", data=np.asarray(ep.observation, dtype=np.float64))
        g.create_dataset("action", data=np.asarray(ep.action, dtype=np.int64))
        g.create_dataset("reward", data=np.asarray(ep.reward, dtype=np.float64))
        g.create_dataset("output", data=np.asarray(ep.output, dtype=np.float32))
        g.create_dataset("output_trace", data=np.asarray(ep.output_trace, dtype=np.float32))
        sg = g.create_group("spikes")
        for name, arr in zip(self._names, ep.stacked_spikes()):
            sg.create_dataset(name, data=arr.astype(_spike_dtype(arr)), compression="gzip", compression_opts=4,
                              shuffle=True)
        self._count += 1

    def commit(self) -> Path:
        """Close the in-memory file and write it atomically over the target."""
        self._file.attrs["n_episodes"] = self._count
        self._file.close()
        write_bytes_atomic(self.path, self._buffer.getbuffer())
        self._buffer = io.BytesIO()
        return self.path

    def abort(self) -> None:
        """Drop the collected traces; the target is not touched."""
        try:
            self._file.close()
        finally:
            self._buffer = io.BytesIO()

    def __enter__(self) -> "TraceWriter":
        return self

    def __exit__(self, exc_type, *exc: object) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


def write_traces(traces: RunTraces, path: str | os.PathLike[str]) -> Path:
    """Write in-memory ``traces`` atomically to ``path`` (layout in the module docstring)."""
    with TraceWriter(path, traces.attrs) as writer:
        for ep in traces.episodes:
            writer.write_episode(ep)
    return Path(path)


def read_traces(path: str | os.PathLike[str], episodes: Collection[int] | None = None) -> RunTraces:
    """Read a trace file (all episodes, or only those with the given indices); ValueError if it is not one.

    The file is checked like a .qsnn file before any data is read (regular file, no links out of the file,
    byte and chunk budgets of :data:`TRACE_LIMITS`).
    """
    if not Path(path).is_file():
        raise ValueError(f"{path}: not a regular file")
    with h5py.File(path, "r", locking=False) as f:
        issues = scan_container(f, TRACE_LIMITS)
        if issues:
            raise ValueError(f"{path}: not a safe trace file: {issues[0]}")
        if f.attrs.get("trace_format") != TRACE_FORMAT:
            raise ValueError(f"{path}: not a {TRACE_FORMAT} file")
        attrs = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in f.attrs.items()}
        names = list(attrs["layer_names"])
        found = []
        for key in sorted(f["episodes"]):
            g = f["episodes"][key]
            if episodes is not None and int(g.attrs["episode"]) not in episodes:
                continue
            steps = int(g.attrs["steps"])
            spikes = [g["spikes"][n][()] for n in names if n in g["spikes"]]
            ep = EpisodeTrace(index=int(g.attrs["episode"]), env_seed=int(g.attrs["env_seed"]),
                              observation=list(g["observation"][()]), action=g["action"][()].tolist(),
                              reward=g["reward"][()].tolist(), output=list(g["output"][()]),
                              output_trace=list(g["output_trace"][()]),
                              spikes=[[s[t] for s in spikes] for t in range(steps)])
            found.append(ep)
    return RunTraces(attrs=attrs, episodes=found)
