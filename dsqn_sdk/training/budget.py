"""Refuse a training budget that ends before the first greedy evaluation (``qsnn train``, exit 2).

The first evaluation comes after ``eval_every`` training episodes, and any one limit ends a run, so
each limit given must cover those episodes. The lower bounds are ones no run can beat:

* ``max_episodes`` must be at least ``eval_every``;
* ``max_steps`` must be at least ``eval_every``: an episode is at least one environment step;
* ``time_limit_s`` and ``cpu_limit_s`` must be at least ``(eval_every + eval_episodes) x T_sim x``
  :data:`MIN_TICK_SECONDS`: the training episodes and the evaluation round take at least one step
  each, and a step runs the network for ``T_sim`` ticks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from .config import TrainingInputError

MIN_TICK_SECONDS = 1e-6
"""A floor on one network tick of a training step, well below what a greedy acting step costs per tick
(``bench/bench_greedy_step.py``; the figures are on the results page)."""


def least_seconds(cfg) -> float:
    """The least time that training up to the first evaluation and that evaluation round could take."""
    return (cfg.eval_every + cfg.eval_episodes) * cfg.T_sim * MIN_TICK_SECONDS


def check_budget(cfg) -> None:
    """TrainingInputError (one line) if a limit of the resolved config ends the run before its first evaluation.

    ``cfg`` is a :class:`~dsqn_sdk.training.config.TrainConfig` with the task's defaults filled in
    (:func:`~dsqn_sdk.training.config.resolve_config`), so ``T_sim`` is known.
    """
    every = cfg.eval_every
    for value, option, why in ((cfg.max_episodes, "--max-episodes", ""),
                               (cfg.max_steps, "--max-steps", f", at least {every} steps")):
        if value is not None and value < every:
            raise TrainingInputError(f"{option} {value} ends the run before its first evaluation "
                                     f"(after --eval-every {every} episodes{why}): "
                                     f"raise {option} or lower --eval-every")
    least = least_seconds(cfg)
    for value, option in ((cfg.time_limit_s, "--time-limit"), (cfg.cpu_limit_s, "--cpu-limit")):
        if value is not None and value < least:
            raise TrainingInputError(f"{option} {value:g} s ends the run before its first evaluation "
                                     f"({every} training + {cfg.eval_episodes} evaluation episodes of "
                                     f"{cfg.T_sim} ticks take at least {least:.3g} s)")


@dataclass(frozen=True)
class Deadline:
    """When a phase of a run must stop: a wall-clock point (``time.perf_counter()``) and/or a CPU-time
    point (``time.process_time()``), whichever comes first; None for no such limit."""

    wall: float | None = None
    cpu: float | None = None

    def passed(self) -> bool:
        return ((self.wall is not None and time.perf_counter() >= self.wall)
                or (self.cpu is not None and time.process_time() >= self.cpu))

    @classmethod
    def share_of(cls, cfg, wall_start: float, cpu_start: float, share: float) -> "Deadline | None":
        """``share`` of the run's ``time_limit_s`` (wall) and ``cpu_limit_s`` (CPU), counted from
        ``wall_start`` / ``cpu_start``; None when the run has neither limit."""
        if cfg.time_limit_s is None and cfg.cpu_limit_s is None:
            return None
        return cls(wall=None if cfg.time_limit_s is None else wall_start + share * cfg.time_limit_s,
                   cpu=None if cfg.cpu_limit_s is None else cpu_start + share * cfg.cpu_limit_s)
