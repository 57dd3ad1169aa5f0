"""Real-time pacer on a fake clock: T_delay = max(0, T_ctrl - T_inf), deadlines, sleep-then-spin."""

from __future__ import annotations

import pytest

from dsqn_sdk.runner import RealtimePacer
from dsqn_sdk.runner.report import deadline_stats


class FakeClock:
    """Time advances by ``tick`` per reading and by the slept amount per sleep."""

    def __init__(self, tick: float = 1e-6):
        self.t = 0.0
        self.tick = tick
        self.sleeps: list[float] = []

    def clock(self) -> float:
        self.t += self.tick
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t += s

    def work(self, s: float) -> None:
        self.t += s


def test_waits_out_the_control_interval_after_a_fast_inference():
    c = FakeClock()
    pacer = RealtimePacer(0.010, spin_s=5e-4, clock=c.clock, sleep=c.sleep)
    pacer.start()
    t0 = c.t
    c.work(0.003)
    delay = pacer.wait()
    assert delay == pytest.approx(0.007, abs=1e-5)
    assert len(c.sleeps) == 1 and c.sleeps[0] == pytest.approx(0.0065, abs=1e-5)   # sleep, then spin
    assert t0 + 0.010 <= c.t < t0 + 0.010 + 1e-5
    assert pacer.inference_times[0] == pytest.approx(0.003, abs=1e-5)


def test_a_slow_inference_waits_nothing_and_counts_as_missed():
    c = FakeClock()
    pacer = RealtimePacer(0.010, clock=c.clock, sleep=c.sleep)
    for t_inf in (0.004, 0.012, 0.015):
        pacer.start()
        c.work(t_inf)
        pacer.wait()
    assert pacer.delays[1] == 0.0 and pacer.delays[2] == 0.0 and c.sleeps and len(c.sleeps) == 1
    stats = deadline_stats(0.010, pacer.inference_times, pacer.delays)
    assert stats.steps == 3 and stats.missed == 2
    assert stats.max_overrun_s == pytest.approx(0.005, abs=1e-5)
    assert stats.mean_overrun_s == pytest.approx(0.0035, abs=1e-5)


def test_wait_before_start_and_bad_interval_are_errors():
    with pytest.raises(ValueError):
        RealtimePacer(0.0)
    with pytest.raises(RuntimeError):
        RealtimePacer(0.01).wait()


def test_step_starts_are_recorded_for_the_achieved_period():
    c = FakeClock()
    pacer = RealtimePacer(0.010, clock=c.clock, sleep=c.sleep)
    for _ in range(3):
        pacer.start()
        c.work(0.002)
        pacer.wait()
        c.work(0.001)   # env.step after the wait
    stats = deadline_stats(0.010, pacer.inference_times, pacer.delays, pacer.starts)
    assert stats.median_period_s == pytest.approx(0.011, abs=1e-4)
