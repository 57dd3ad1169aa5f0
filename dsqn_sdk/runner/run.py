"""The closed-loop runner: a .qsnn model controls its gymnasium task through a backend.

One control step is one straight line::

    observation -> Encoder.raster, key (seed, episode, step) -> backend.infer
                -> decode_action(result.output) -> [real-time wait] -> env.step(action)

The encoder's raster goes to the backend as it is (every backend takes a raster or spike lists; the
spike lists of a raster are ``dsqn_sdk.spikes.raster_to_spike_lists(raster)``), so no step converts
between the two forms. Per-step figures are appended to flat lists and summarised per episode;
energy figures are summed lazily (see :class:`~dsqn_sdk.runner.report.EnergyTally`), and traces
and real-time pacing cost nothing unless asked for.

Episode ``i`` always runs with env seed ``seed + i`` and encoding keys ``(seed, i, step)``, so a run
with ``num_envs=K`` (K environments + ``backend.infer_batch``) gives the same per-episode rewards as
K single runs. The K environments are the task's own vectorised implementation when gymnasium has one
the runner can seed per episode (CartPole), gymnasium's ``SyncVectorEnv`` (or ``AsyncVectorEnv``)
otherwise; either way every sub-env episode starts exactly where ``env.reset(seed=seed + i)`` starts
(see :mod:`dsqn_sdk.runner.environment`).
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from pydantic import PrivateAttr

from ..atomic_write import refuse_overwriting_inputs
from ..backend import Backend, BatchInferResult
from ..decoding import decode_action
from ..encoding import Encoder
from ..format import QSNNModel, read_qsnn_isolated
from ..models import model_file
from ..registry import get_backend
from ..tasks import EnvMismatch, check_env_matches, env_factory
from .environment import VECTOR_MODES, VectorTask, make_vector_task
from .pacing import RealtimePacer
from .report import (
    EnergyTally,
    EpisodeReport,
    ModelInfo,
    RunReport,
    Summary,
    deadline_stats,
    latency_stats,
    spike_stats_from_total,
    summarise,
)
from .traces import EpisodeTrace, RunTraces, TraceWriter, check_record_budget, layer_names
from .video import check_video_support, first_episode_video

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
    path = model_file(model)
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
    spike_total: np.ndarray | None = None
    """spikes per layer (input first) summed over the episode's inferences"""
    inference_times: list[float] = field(default_factory=list)
    delays: list[float] = field(default_factory=list)
    trace: EpisodeTrace | None = None
    _report: EpisodeReport | None = None
    """the report once made (for the progress callback), reused for the run's report"""

    def report(self, backend: str, control_interval_s: float | None) -> EpisodeReport:
        """The episode's report (made once: the episode's figures no longer change when it is asked for)."""
        if self._report is None:
            self._report = self._make_report(backend, control_interval_s)
        return self._report

    def _make_report(self, backend: str, control_interval_s: float | None) -> EpisodeReport:
        per_inf, per_episode = self.energy.figures(backend)
        deadline = (deadline_stats(control_interval_s, self.inference_times, self.delays)
                    if control_interval_s is not None else None)
        spikes = spike_stats_from_total(self.spike_total if self.spike_total is not None else [], self.steps)
        return EpisodeReport(index=self.index, env_seed=self.env_seed, reward=self.reward, steps=self.steps,
                             latency_s=latency_stats(self.latencies), energy_per_inference=per_inf[0],
                             energy_per_episode=per_episode[0], energy_per_inference_all=per_inf,
                             energy_per_episode_all=per_episode, spikes_per_inference=spikes,
                             deadline=deadline)


def _spikes_per_layer(result: BatchInferResult) -> np.ndarray:
    """(B, layers) spikes per item of a batch result, from the counts' array form when they offer one."""
    as_array = getattr(result.counts, "spikes_per_layer", None)
    if as_array is not None:
        return np.asarray(as_array, dtype=np.int64)
    return np.array([c.spikes_per_layer for c in result.counts], dtype=np.int64)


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
    backend_options: dict[str, object] | None = None,
    vector_mode: str = "auto",
    render: str | os.PathLike[str] | None = None,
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
    called with each finished episode's report. ``backend_options`` go to the backend's constructor
    when ``backend`` is a name. ``vector_mode`` picks the K environments of
    ``num_envs`` > 1: 'auto' (the task's own vectorised implementation when the runner can seed it,
    else 'sync'), 'native', 'sync' (gymnasium ``SyncVectorEnv``) or 'async' (``AsyncVectorEnv``); the
    rewards are the same whichever runs. ``render`` writes a video of the first episode to this .mp4
    file through gymnasium's ``RecordVideo`` (one environment only; needs the ``video`` extra).
    """
    _check_run_options(episodes, start_episode, num_envs, vector_mode)
    qmodel, model_path = resolve_model(model)
    if record is not None and model_path is not None:
        refuse_overwriting_inputs([("record file", record)], [("model", model_path)])
    run_warnings: list[str] = []
    file_env = qmodel.metadata.task.env_id
    if env_id is not None and env_id != file_env:
        run_warnings.append(f"forcing environment '{env_id}'; the model was made for '{file_env}'")
    env_id = env_id or file_env
    make_env = env_factory(env_id)
    if render is not None:
        if num_envs != 1:
            raise ValueError("a video (render=) records one environment: use num_envs=1")
        check_video_support(env_id)

    owns_backend = isinstance(backend, str)
    be = get_backend(backend, **(backend_options or {})) if isinstance(backend, str) else backend
    try:
        recording = record is not None or keep_traces
        traced_at_once = (episodes if keep_traces else min(num_envs, episodes)) if recording else None
        _check_env(make_env, qmodel, env_id, traced_at_once, episodes)
        be.prepare(qmodel)
        trace_attrs = _trace_attrs(qmodel, env_id, be.name, seed, model_path)
        control_interval = qmodel.metadata.timing.T_sim * qmodel.metadata.timing.tick_s if realtime else None
        pacer = RealtimePacer(control_interval) if control_interval is not None else None
        if pacer is not None:
            _untimed_inference(be, qmodel, None if num_envs == 1 else min(num_envs, episodes))
        writer = TraceWriter(record, trace_attrs) if record is not None else None
        encoder = Encoder.for_model(qmodel)
        encoder.raster(np.zeros(qmodel.feature_scale.shape[0], np.float32))   # loads its compiled code, untimed
        loop = _Loop(model=qmodel, backend=be, encoder=encoder, seed=seed,
                     first_episode=start_episode, pacer=pacer, record=RECORD_ITEMS if recording else (),
                     progress=progress, writer=writer, keep_traces=keep_traces)
        try:
            t_start = time.perf_counter()
            logs = loop.run(env_id, make_env, episodes, num_envs, vector_mode, render)
            wall = time.perf_counter() - t_start
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        if writer is not None:
            writer.commit()
        backend_runs = be.run_summary()
    finally:
        if owns_backend:
            be.close()

    logs.sort(key=lambda log: log.index)
    reports = [log.report(be.name, control_interval) for log in logs]
    report = TracedRunReport(
        model=_model_info(qmodel, model_path), env_id=env_id, backend=be.name, seed=seed,
        num_envs=min(num_envs, episodes), realtime=realtime,
        latency_basis="per-inference" if num_envs == 1 else "batch-amortised",
        record=str(record) if record is not None else None, video=str(render) if render is not None else None,
        warnings=run_warnings, episodes=reports, summary=_run_summary(logs, reports, be.name, pacer, wall),
        backend_runs=backend_runs)
    if keep_traces:
        report._traces = RunTraces(attrs=trace_attrs, episodes=[log.trace for log in logs])
    return report


def _check_run_options(episodes: int, start_episode: int, num_envs: int, vector_mode: str) -> None:
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if start_episode < 0:
        raise ValueError(f"start_episode must be >= 0, got {start_episode}")
    if not 1 <= num_envs <= MAX_NUM_ENVS:
        raise ValueError(f"num_envs must be in [1, {MAX_NUM_ENVS}], got {num_envs}")
    if vector_mode not in VECTOR_MODES:
        raise ValueError(f"unknown vector_mode {vector_mode!r}; choose one of {', '.join(VECTOR_MODES)}")


def _check_env(make_env: Callable[[], gym.Env], model: QSNNModel, env_id: str, traced_at_once: int | None,
               episodes: int) -> None:
    """Refuse an environment that does not fit the model, and, when ``traced_at_once`` episodes keep
    traces in memory at once, a run whose traces would not fit the recording budget."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"gymnasium\..*")
        probe = make_env()
    try:
        check_env_matches(probe, model, env_id)
        if traced_at_once is not None:
            steps = (probe.spec.max_episode_steps if probe.spec is not None else None) or 1000
            check_record_budget(model.T_sim, model.layer_sizes, steps, traced_at_once, episodes)
    finally:
        probe.close()


def _untimed_inference(backend: Backend, model: QSNNModel, batch: int | None) -> None:
    """One inference (``infer``, or ``infer_batch`` of ``batch`` rasters) before a paced run, so that one-off
    start-up costs (JIT compilation, loading a device) are not reported as a missed deadline of the first
    step."""
    idle = np.zeros((model.T_sim, model.input_size), dtype=np.float32)
    if batch is None:
        backend.infer(idle)
    else:
        backend.infer_batch(np.stack([idle] * batch))


def _trace_attrs(model: QSNNModel, env_id: str, backend: str, seed: int, model_path: str | None) -> dict:
    """The run-level attributes of a trace file (see :mod:`dsqn_sdk.runner.traces`)."""
    meta = model.metadata
    n_spiking = sum(1 for layer in model.layers if layer.meta.spiking)
    return dict(
        env_id=env_id, backend=backend, seed=seed, T_sim=meta.timing.T_sim, tick_s=meta.timing.tick_s,
        layer_sizes=np.asarray(model.layer_sizes, dtype=np.int64), layer_names=layer_names(n_spiking),
        action_labels=meta.task.action_labels or [str(a) for a in range(model.output_size)],
        model_path=model_path or "", model_sha256=meta.root.content_sha256 or "")


def _model_info(model: QSNNModel, model_path: str | None) -> ModelInfo:
    meta = model.metadata
    return ModelInfo(path=model_path, model_name=meta.root.model_name, content_sha256=meta.root.content_sha256,
                     env_id=meta.task.env_id, T_sim=meta.timing.T_sim, tick_s=meta.timing.tick_s,
                     generator=meta.encoding.generator, layer_sizes=model.layer_sizes)


def _run_summary(logs: list[_EpisodeLog], reports: list[EpisodeReport], backend: str,
                 pacer: RealtimePacer | None, wall_s: float) -> Summary:
    """The run's summary over its episodes' logs (in episode order) and reports."""
    run_energy = EnergyTally()
    for log in logs:
        run_energy.merge(log.energy)
    spike_totals = [log.spike_total for log in logs if log.spike_total is not None]
    return summarise(
        reports, latencies=[x for log in logs for x in log.latencies],
        energy=run_energy, spikes=spike_stats_from_total(np.sum(spike_totals, axis=0) if spike_totals else [],
                                                         sum(log.steps for log in logs)),
        # per control step (one batch is one step of K envs)
        deadline=(deadline_stats(pacer.control_interval_s, pacer.inference_times, pacer.delays, pacer.starts)
                  if pacer else None),
        backend=backend, wall_time_s=wall_s)


@dataclass
class _StepFigures:
    """A vectorised run's figures per control step (one batch for every live env), which the finished
    episodes' logs take their ranges of."""

    latency: list[float] = field(default_factory=list)
    """batch latency / live envs"""
    energy: list = field(default_factory=list)
    """the batch's energy figures"""
    share: list[float] = field(default_factory=list)
    """1 / live envs: one env's share of the batch's energy"""
    _tallies: dict[tuple[int, int], EnergyTally] = field(default_factory=dict)

    def energy_over(self, span: slice) -> EnergyTally:
        """The energy tally of one env over the control steps ``span``; episodes that ran over the same
        steps (K episodes of equal length started together) share one, summed once."""
        key = (span.start, span.stop)
        tally = self._tallies.get(key)
        if tally is None:
            tally = self._tallies[key] = EnergyTally()
            tally.add_many(self.energy[span], self.share[span])
        return tally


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

    def run(self, env_id: str, make_env: Callable[[], gym.Env], episodes: int, num_envs: int, vector_mode: str,
            render: str | os.PathLike[str] | None) -> list[_EpisodeLog]:
        """Every episode's log: one environment (recorded to ``render`` if given) or min(num_envs, episodes)
        at once."""
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"gymnasium\..*")
            if num_envs == 1:
                video = first_episode_video(env_id, render) if render is not None else nullcontext(make_env)
                with video as single_env:
                    return self.run_single(single_env, episodes)
            k = min(num_envs, episodes)
            return self.run_vector(make_vector_task(env_id, make_env, k, vector_mode), episodes, k)

    def run_single(self, make_env: Callable[[], gym.Env], episodes: int) -> list[_EpisodeLog]:
        env = make_env()
        logs = []
        try:
            for episode in range(self.first_episode, self.first_episode + episodes):
                log = self._run_episode(env, episode)
                logs.append(log)
                self._finish(log)
        finally:
            env.close()
        return logs

    def _run_episode(self, env: gym.Env, episode: int) -> _EpisodeLog:
        log = self._new_log(episode)
        encode, infer, pacer, trace, record = self.encoder.raster, self.backend.infer, self.pacer, log.trace, self.record
        seed = self.seed
        latencies, energies, spikes = log.latencies, [], []
        reward_sum = 0.0
        step = 0
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            if pacer:
                pacer.start()
            result = infer(encode(obs, seed, episode, step), record=record)
            action = decode_action(result.output)
            if pacer:
                pacer.wait()
            if trace is not None:
                trace.add_step(obs, action, result.output, result.output_trace, result.spikes)
            obs, reward, terminated, truncated, _ = env.step(action)
            reward_sum += float(reward)
            step += 1
            latencies.append(result.latency_s)
            energies.append(result.energy)
            spikes.append(result.counts.spikes_per_layer)
            if trace is not None:
                trace.add_reward(reward)
            done = terminated or truncated
        log.reward, log.steps = reward_sum, step
        log.energy.add_many(energies, [1.0] * step)
        log.spike_total = np.asarray(spikes, dtype=np.int64).sum(axis=0)
        if pacer:
            log.inference_times = pacer.inference_times[-step:]
            log.delays = pacer.delays[-step:]
        return log

    def run_vector(self, envs: VectorTask, episodes: int, k: int) -> list[_EpisodeLog]:
        """K episodes at a time; slot j's episode runs on consecutive control steps, so its per-step
        figures are a range of the run's per-step lists."""
        logs: list[_EpisodeLog] = []
        first, end = self.first_episode, self.first_episode + episodes
        slots: list[_EpisodeLog | None] = [self._new_log(first + j) for j in range(k)]
        first_step = np.zeros(k, dtype=np.int64)        # control step at which slot j's episode began
        steps = np.zeros(k, dtype=np.int64)
        rewards_sum = np.zeros(k, dtype=np.float64)
        episode_of = np.arange(first, first + k, dtype=np.int64)
        live = np.ones(k, dtype=bool)
        n_live = k
        spike_sum: np.ndarray | None = None
        per_step = _StepFigures()
        step_latency, step_energy, step_share = per_step.latency, per_step.energy, per_step.share
        pacer, record = self.pacer, self.record
        next_episode = first + k
        try:
            obs = envs.start([self.seed + first + j for j in range(k)])
            n_step = 0
            while n_live:
                # while every slot is live (most steps), a slice: views instead of index copies
                active = slice(None) if n_live == k else np.flatnonzero(live)
                if pacer:
                    pacer.start()
                rasters = self.encoder.rasters(obs[active], self.seed, episode_of[active], steps[active])
                result = self.backend.infer_batch(rasters, record=record)
                chosen = decode_action(result.output)
                if pacer:
                    pacer.wait()
                if n_live == k:
                    actions = chosen
                else:
                    actions = np.zeros(k, dtype=np.int64)
                    actions[active] = chosen
                step_latency.append(result.latency_s / n_live)
                step_energy.append(result.energy)
                step_share.append(1.0 / n_live)
                per_item = _spikes_per_layer(result)
                if spike_sum is None:
                    spike_sum = np.zeros((k, per_item.shape[1]), dtype=np.int64)
                spike_sum[active] += per_item
                if record:
                    for b, j in enumerate(np.flatnonzero(live)):
                        slots[j].trace.add_step(
                            obs[j], int(chosen[b]), result.output[b],
                            result.output_trace[b] if result.output_trace is not None else None,
                            [s[b] for s in result.spikes] if result.spikes is not None else None)
                obs, rewards, terminated, truncated = envs.step(actions)
                n_step += 1
                rewards_sum[active] += rewards[active]
                steps[active] += 1
                if record:
                    for j in np.flatnonzero(live):
                        slots[j].trace.add_reward(rewards[j])
                done = (terminated | truncated) & live
                if not done.any():
                    continue
                seeds: list[int | None] = [None] * k
                for j in np.flatnonzero(done):
                    log = slots[j]
                    self._close_slot(log, int(steps[j]), float(rewards_sum[j]), spike_sum[j],
                                     slice(int(first_step[j]), n_step), per_step)
                    logs.append(log)
                    self._finish(log)
                    if next_episode < end:
                        slots[j] = self._new_log(next_episode)
                        seeds[j] = self.seed + next_episode
                        episode_of[j] = next_episode
                        next_episode += 1
                    else:
                        slots[j] = None
                        live[j] = False
                        n_live -= 1
                    first_step[j] = n_step
                    steps[j] = 0
                    rewards_sum[j] = 0.0
                    spike_sum[j] = 0
                obs = envs.start(seeds)
        finally:
            envs.close()
        return logs

    def _close_slot(self, log: _EpisodeLog, steps: int, reward: float, spike_total: np.ndarray, span: slice,
                    per_step: "_StepFigures") -> None:
        """Fill a finished vector-run episode's log from the run's per-step figures (its steps: ``span``)."""
        log.steps, log.reward, log.spike_total = steps, reward, spike_total.copy()
        log.latencies = per_step.latency[span]
        log.energy = per_step.energy_over(span)
        if self.pacer:
            log.inference_times = self.pacer.inference_times[span]
            log.delays = self.pacer.delays[span]


__all__ = ["EnvMismatch", "TracedRunReport", "resolve_model", "run_model"]
