"""Real-time pacing of the control loop (after the paper's timing logic).

The control interval is T_ctrl = T_sim x tick_s. Each step's inference time T_inf is measured on a
monotonic clock from the moment the observation is in hand until the action is decoded; the loop
then waits T_delay = max(0, T_ctrl - T_inf) before the action is applied. The wait sleeps until
``spin_s`` before the target and busy-waits the rest, because ``time.sleep`` overshoots by tens
to hundreds of microseconds. A step with T_inf > T_ctrl missed its deadline by T_inf - T_ctrl.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class RealtimePacer:
    """Waits out each control interval and records T_inf and the delay of every step."""

    def __init__(self, control_interval_s: float, *, spin_s: float = 5e-4,
                 clock: Callable[[], float] = time.perf_counter, sleep: Callable[[float], None] = time.sleep):
        if not control_interval_s > 0:
            raise ValueError(f"control interval must be > 0 s, got {control_interval_s}")
        self.control_interval_s = float(control_interval_s)
        self.spin_s = spin_s
        self._clock = clock
        self._sleep = sleep
        self._t0: float | None = None
        self.inference_times: list[float] = []
        self.delays: list[float] = []
        self.starts: list[float] = []
        """clock reading at the start of every step (the achieved control period is their spacing)"""

    def start(self) -> None:
        """Mark the moment the step's observation is in hand."""
        self._t0 = self._clock()
        self.starts.append(self._t0)

    def wait(self) -> float:
        """Record T_inf since :meth:`start`, wait T_delay = max(0, T_ctrl - T_inf); return T_delay."""
        if self._t0 is None:
            raise RuntimeError("RealtimePacer.wait() called before start()")
        t_inf = self._clock() - self._t0
        delay = max(0.0, self.control_interval_s - t_inf)
        target = self._t0 + self.control_interval_s
        if delay > 0:
            coarse = target - self._clock() - self.spin_s
            if coarse > 0:
                self._sleep(coarse)
            while self._clock() < target:
                pass
        self.inference_times.append(t_inf)
        self.delays.append(delay)
        self._t0 = None
        return delay
