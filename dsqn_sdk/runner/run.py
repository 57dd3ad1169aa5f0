"""The closed-loop runner: a .qsnn model controls its gymnasium task through a backend.

One control step is one straight line::

    observation -> Encoder.spike_lists / .raster, key (seed, episode, step) -> backend.infer
                -> decode_action(result.output) -> [real-time wait] -> env.step(action)

Episode ``i`` always runs with env seed ``seed + i`` and encoding keys ``(seed, i, step)``, so a run
with ``num_envs=K`` (gymnasium ``SyncVectorEnv`` + ``backend.infer_batch``) gives the same
per-episode rewards as K single runs. The vector env runs with autoreset *disabled*: gymnasium's
default NEXT_STEP mode and SAME_STEP both reset a finished sub-env without a seed, which would
break the episode-to-seed rule, so finished sub-envs are reset here, explicitly, with
``reset(seed=..., options={"reset_mask": done})``.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
from pydantic import PrivateAttr

from ..atomic_write import refuse_overwriting_inputs
from ..backend import Backend, BatchInferResult
from ..decoding import decode_action
from ..encoding import Encoder
from ..energy import EnergyEstimate
from ..format import QSNNModel, read_qsnn_isolated
from ..models import SHIPPED, shipped_model_path
from ..registry import get_backend
from .environment import EnvMismatch, check_env_matches, make_env_factory
from .pacing import RealtimePacer
from .report import (
    EpisodeReport,
    ModelInfo,
    RunReport,
    EnergyTally,
    deadline_stats,
    latency_stats,
    spike_stats,
    summarise,
)
from .traces import EpisodeTrace, RunTraces, TraceWriter, check_record_budget, layer_names

RECORD_ITEMS = ("spikes", "output_trace")
MAX_NUM_ENVS = 1024
"""Cap on environments stepped at once (each gymnasium env holds its own state)."""


class TracedRunReport(RunReport):
    """A :class:`RunReport` that also carries the in-memory traces (not part of the JSON)."""

    _traces: RunTraces | None = PrivateAttr(default=None)

    @property
    def traces(self) -> RunTraces | None:
        """Per-step traces when the run recorded them (``record=`` or ``keep_traces=True``)."""
        return self._traces


def resolve_model(model: QSNNModel | str | os.PathLike[str]) -> tuple[QSNNModel, str | None]:
    """A model and its path from a model, a .qsnn path, or a shipped short name ('cartpole', 'acrobot').

    Raises :class:`~dsqn_sdk.format.QSNNFormatError` (with its code) for a missing or invalid file. A file
    is read in a child process with a time and memory budget (``read_qsnn_isolated``).
    """
    if isinstance(model, QSNNModel):
        return model, None
    path = Path(model)
    if not path.exists() and str(model) in SHIPPED:
        path = shipped_model_path(str(model))
    return read_qsnn_isolated(path), str(path)


@dataclass
class _EpisodeLog:
    """Per-inference figures of one episode while it runs."""

    index: int
    env_seed: int
    reward: float = 0.0
    steps: int = 0
    latencies: list[float] = field(default_factory=list)
    energy: EnergyTally = field(default_factory=EnergyTally)
    spikes: list[list[int]] = field(default_factory=list)
    inference_times: list[float] = field(default_factory=list)
    delays: list[float] = field(default_factory=list)
    trace: EpisodeTrace | None = None

    def report(self, backend: str, control_interval_s: float | None) -> EpisodeReport:
        per_inf, per_episode = self.energy.figures(backend)
        deadline = (deadline_stats(control_interval_s, self.inference_times, self.delays)
                    if control_interval_s is not None else None)
        return EpisodeReport(index=self.index, env_seed=self.env_seed, reward=self.reward, steps=self.steps,
                             latency_s=latency_stats(self.latencies), energy_per_inference=per_inf,
                             energy_per_episode=per_episode, spikes_per_inference=spike_stats(self.spikes),
                             deadline=deadline)


def _batch_item_energy(result: BatchInferResult, batch: int) -> list[EnergyEstimate]:
    """Energy of one item of a batch: the backend's batch figures shared equally over its items."""
    return [e if e.value is None else e.model_copy(update={"value": e.value / batch}) for e in result.energy]


def run_model(
    model: QSNNModel | str | os.PathLike[str],
    backend: str | Backend = "emulator",
    *,
    episodes: int = 10,
    seed: int = 0,
    start_episode: int = 0,
    realtime: bool = False,
    num_envs: int = 1,
    record: str | os.PathLike[str] | None = None,
    keep_traces: bool = False,
    env_id: str | None = None,
    progress: Callable[[EpisodeReport], None] | None = None,
) -> TracedRunReport:
    """Run ``model`` in closed loop for ``episodes`` episodes and report per episode and overall.

    ``model``: a :class:`QSNNModel`, a .qsnn path or a shipped short name. ``backend``: a registered
    backend name or a ready :class:`Backend` instance (prepared here; closed here only if created
    here). Episodes are numbered ``start_episode, start_episode + 1, ...``; episode i runs with env
    seed ``seed + i`` and encoding keys ``(seed, i, step)``, so any episode can be re-run alone.
    ``realtime`` paces every step to T_ctrl = T_sim x tick_s. ``num_envs`` > 1 steps that many
    environments at once through ``infer_batch``. ``record`` writes per-step traces to an HDF5 file
    (see :mod:`dsqn_sdk.runner.traces`), streamed episode by episode and renamed into place at the
    end; ``keep_traces`` keeps them on ``report.traces`` (every episode in memory: mind long runs).
    ``env_id`` forces another environment than the file's (a warning is added). ``progress`` is
    called with each finished episode's report.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if start_episode < 0:
        raise ValueError(f"start_episode must be >= 0, got {start_episode}")
    if not 1 <= num_envs <= MAX_NUM_ENVS:
        raise ValueError(f"num_envs must be in [1, {MAX_NUM_ENVS}], got {num_envs}")
    qmodel, model_path = resolve_model(model)
    if record is not None and model_path is not None:
        refuse_overwriting_inputs([("record file", record)], [("model", model_path)])
    meta = qmodel.metadata
    run_warnings: list[str] = []
    file_env = meta.task.env_id
    if env_id is not None and env_id != file_env:
        run_warnings.append(f"forcing environment '{env_id}'; the model was made for '{file_env}'")
    env_id = env_id or file_env
    make_env = make_env_factory(env_id)

    owns_backend = isinstance(backend, str)
    be = get_backend(backend) if isinstance(backend, str) else backend
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"gymnasium\..*")
            probe = make_env()
        try:
            check_env_matches(probe, qmodel, env_id)
            if record is not None or keep_traces:
                steps = (probe.spec.max_episode_steps if probe.spec is not None else None) or 1000
                check_record_budget(qmodel.T_sim, qmodel.layer_sizes, steps,
                                    episodes if keep_traces else min(num_envs, episodes), episodes)
        finally:
            probe.close()
        be.prepare(qmodel)
        recording = record is not None or keep_traces
        n_spiking = sum(1 for layer in qmodel.layers if layer.meta.spiking)
        trace_attrs = dict(
            env_id=env_id, backend=be.name, seed=seed, T_sim=meta.timing.T_sim, tick_s=meta.timing.tick_s,
            layer_sizes=np.asarray(qmodel.layer_sizes, dtype=np.int64), layer_names=layer_names(n_spiking),
            action_labels=meta.task.action_labels or [str(a) for a in range(qmodel.output_size)],
            model_path=model_path or "", model_sha256=meta.root.content_sha256 or "")
        control_interval = meta.timing.T_sim * meta.timing.tick_s if realtime else None
        pacer = RealtimePacer(control_interval) if control_interval is not None else None
        if pacer is not None:
            # one untimed inference first, so one-off start-up costs (JIT compilation, loading a
            # device) are not reported as a missed deadline of the first step
            idle = np.zeros((qmodel.T_sim, qmodel.input_size), dtype=np.float32)
            if num_envs == 1:
                be.infer(idle)
            else:
                be.infer_batch(np.stack([idle] * min(num_envs, episodes)))
        writer = TraceWriter(record, trace_attrs) if record is not None else None
        loop = _Loop(model=qmodel, backend=be, encoder=Encoder.for_model(qmodel), seed=seed,
                     first_episode=start_episode, pacer=pacer, record=RECORD_ITEMS if recording else (),
                     progress=progress, writer=writer, keep_traces=keep_traces)
        try:
            t_start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"gymnasium\..*")
                if num_envs == 1:
                    logs = loop.run_single(make_env, episodes)
                else:
                    logs = loop.run_vector(make_env, episodes, min(num_envs, episodes))
            wall = time.perf_counter() - t_start
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        if writer is not None:
            writer.commit()
    finally:
        if owns_backend:
            be.close()

    logs.sort(key=lambda log: log.index)
    reports = [log.report(be.name, control_interval) for log in logs]
    run_energy = EnergyTally()
    for log in logs:
        run_energy.merge(log.energy)
    summary = summarise(
        reports, latencies=[x for log in logs for x in log.latencies],
        energy=run_energy, spikes=[s for log in logs for s in log.spikes],
        # per control step (one batch is one step of K envs)
        deadline=deadline_stats(control_interval, pacer.inference_times, pacer.delays, pacer.starts) if pacer else None,
        backend=be.name, wall_time_s=wall)
    info = ModelInfo(path=model_path, model_name=meta.root.model_name, content_sha256=meta.root.content_sha256,
                     env_id=file_env, T_sim=meta.timing.T_sim, tick_s=meta.timing.tick_s,
                     generator=meta.encoding.generator, layer_sizes=qmodel.layer_sizes)
    report = TracedRunReport(
        model=info, env_id=env_id, backend=be.name, seed=seed, num_envs=min(num_envs, episodes), realtime=realtime,
        latency_basis="per-inference" if num_envs == 1 else "batch-amortised",
        record=str(record) if record is not None else None, warnings=run_warnings, episodes=reports,
        summary=summary)
    if keep_traces:
        report._traces = RunTraces(attrs=trace_attrs, episodes=[log.trace for log in logs])
    return report


@dataclass
class _Loop:
    """The control loop proper, single or vectorised; everything it needs is fixed per run."""

    model: QSNNModel
    backend: Backend
    encoder: Encoder
    seed: int
    first_episode: int
    pacer: RealtimePacer | None
    record: Sequence[str]
    progress: Callable[[EpisodeReport], None] | None
    writer: TraceWriter | None
    keep_traces: bool

    def _encode(self, obs: np.ndarray, episode: int, step: int):
        if self.encoder.generator == "current":
            return self.encoder.raster(obs, self.seed, episode, step)
        return self.encoder.spike_lists(obs, self.seed, episode, step)

    def _finish(self, log: _EpisodeLog) -> None:
        if self.writer is not None:
            self.writer.write_episode(log.trace)
        if not self.keep_traces:
            log.trace = None   # written: free its memory
        if self.progress is not None:
            self.progress(log.report(self.backend.name, self.pacer.control_interval_s if self.pacer else None))

    def _new_log(self, episode: int) -> _EpisodeLog:
        log = _EpisodeLog(index=episode, env_seed=self.seed + episode)
        if self.record:
            log.trace = EpisodeTrace(index=episode, env_seed=self.seed + episode)
        return log

    def run_single(self, make_env: Callable[[], gym.Env], episodes: int) -> list[_EpisodeLog]:
        env = make_env()
        logs = []
        try:
            for episode in range(self.first_episode, self.first_episode + episodes):
                log = self._new_log(episode)
                obs, _ = env.reset(seed=self.seed + episode)
                done = False
                while not done:
                    if self.pacer:
                        self.pacer.start()
                    spikes = self._encode(obs, episode, log.steps)
                    result = self.backend.infer(spikes, record=self.record)
                    action = decode_action(result.output)
                    if self.pacer:
                        self.pacer.wait()
                        log.inference_times.append(self.pacer.inference_times[-1])
                        log.delays.append(self.pacer.delays[-1])
                    if log.trace is not None:
                        log.trace.add_step(obs, action, result.output, result.output_trace, result.spikes)
                    obs, reward, terminated, truncated, _ = env.step(action)
                    log.reward += float(reward)
                    log.steps += 1
                    log.latencies.append(result.latency_s)
                    log.energy.add(result.energy)
                    log.spikes.append(result.counts.spikes_per_layer)
                    if log.trace is not None:
                        log.trace.add_reward(reward)
                    done = terminated or truncated
                logs.append(log)
                self._finish(log)
        finally:
            env.close()
        return logs

    def run_vector(self, make_env: Callable[[], gym.Env], episodes: int, k: int) -> list[_EpisodeLog]:
        envs = gym.vector.SyncVectorEnv([make_env] * k, copy=False,
                                        autoreset_mode=gym.vector.AutoresetMode.DISABLED)
        logs: list[_EpisodeLog] = []
        first, end = self.first_episode, self.first_episode + episodes
        slots: list[_EpisodeLog | None] = [self._new_log(first + j) for j in range(k)]
        next_episode = first + k
        try:
            obs, _ = envs.reset(seed=[self.seed + first + j for j in range(k)])
            while any(s is not None for s in slots):
                active = [j for j, s in enumerate(slots) if s is not None]
                if self.pacer:
                    self.pacer.start()
                rasters = self.encoder.rasters(obs[active], self.seed, [slots[j].index for j in active],
                                               [slots[j].steps for j in active])
                result = self.backend.infer_batch(rasters, record=self.record)
                chosen = decode_action(result.output)
                if self.pacer:
                    self.pacer.wait()
                actions = np.zeros(k, dtype=np.int64)
                actions[active] = chosen
                energy = _batch_item_energy(result, len(active))
                latency = result.latency_s / len(active)
                for b, j in enumerate(active):
                    log = slots[j]
                    if log.trace is not None:
                        log.trace.add_step(obs[j], int(chosen[b]), result.output[b],
                                           result.output_trace[b] if result.output_trace is not None else None,
                                           [s[b] for s in result.spikes] if result.spikes is not None else None)
                obs, rewards, terminated, truncated, _ = envs.step(actions)
                done = terminated | truncated
                reset_seeds: list[int | None] = [None] * k
                for b, j in enumerate(active):
                    log = slots[j]
                    log.reward += float(rewards[j])
                    log.steps += 1
                    log.latencies.append(latency)
                    log.energy.add(energy)
                    log.spikes.append(result.counts[b].spikes_per_layer)
                    if self.pacer:
                        log.inference_times.append(self.pacer.inference_times[-1])
                        log.delays.append(self.pacer.delays[-1])
                    if log.trace is not None:
                        log.trace.add_reward(rewards[j])
                    if done[j]:
                        logs.append(log)
                        self._finish(log)
                        if next_episode < end:
                            slots[j] = self._new_log(next_episode)
                            reset_seeds[j] = self.seed + next_episode
                            next_episode += 1
                        else:
                            slots[j] = None
                if done.any():
                    # idle sub-envs that finished are reset too (unseeded; their results are unused),
                    # because a disabled-autoreset vector env must not step a finished sub-env
                    obs, _ = envs.reset(seed=reset_seeds, options={"reset_mask": done.copy()})
        finally:
            envs.close()
        return logs


__all__ = ["EnvMismatch", "TracedRunReport", "resolve_model", "run_model"]
