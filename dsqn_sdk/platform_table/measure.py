"""Energy from sustained windows: replay an episode's inputs in a loop, subtract an idle baseline.

One inference lasts microseconds to milliseconds, far below the ~1 s an energy counter needs
(:data:`dsqn_sdk.energy.MIN_WINDOW_S`), so a per-inference figure can only be an average over a
sustained loop:

1. **active window**: the recorded input rasters of an episode go through the backend back to
   back, round and round, for at least ``max(window_s, the counter's minimum window)``;
2. **idle window**: as long again with the model loaded and nothing running;
3. measured energy per inference = (E_active - P_idle x t_active) / N, labelled *measured* (method
   and both windows in its source). A counter that is missing, unreadable, or a window that came out
   too short gives *unavailable* with the reason, never 0.

Beside it, a *modelled* host figure: the process's CPU seconds in the active window x a per-core
power (``core_power_w``, default :data:`DEFAULT_CORE_POWER_W`), divided by N.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from ..energy import EnergyCounter, EnergyEstimate, EnergyWindow, NvmlCounter, RaplCounter

DEFAULT_CORE_POWER_W = 10.0
"""Per-core power of the modelled CPU figure, 10 W: the order of a busy server core (5-10 W dynamic
is typical); set your CPU's figure with ``core_power_w`` / ``--core-power``. Uncertainty +-100 %."""
DEFAULT_WINDOW_S = 2.0
"""default length of the active (and of the idle) window, seconds"""


@dataclass(frozen=True)
class PowerFigure:
    """A mean power with the same labels as an energy figure."""

    value: float | None
    kind: str
    method: str
    source: str

    def to_dict(self) -> dict:
        return {"value": self.value, "unit": "W", "kind": self.kind, "method": self.method, "source": self.source}


@dataclass(frozen=True)
class SustainedMeasurement:
    """What one active + idle window pair gave."""

    calls: int
    active_s: float
    cpu_s: float
    energy_per_call: EnergyEstimate
    """measured (idle subtracted) or unavailable"""
    dynamic_power: PowerFigure
    idle_power: PowerFigure
    cpu_energy_per_call: EnergyEstimate
    """modelled from process CPU time x per-core power"""
    cpu_power: PowerFigure


def host_counter(device: str = "cpu") -> EnergyCounter:
    """NVML for a CUDA device ('cuda', 'cuda:N'), RAPL for the host CPU."""
    if device.startswith("cuda"):
        index = int(device.split(":", 1)[1]) if ":" in device else 0
        return NvmlCounter(index)
    return RaplCounter()


def _unavailable_power(method: str, reason: str) -> PowerFigure:
    return PowerFigure(value=None, kind="unavailable", method=method, source=reason)


def sustained_measurement(call: Callable[[], object], counter: EnergyCounter, *, window_s: float = DEFAULT_WINDOW_S,
                          core_power_w: float = DEFAULT_CORE_POWER_W, clock_ns: Callable[[], int] | None = None,
                          cpu_clock: Callable[[], float] | None = None,
                          idle: Callable[[float], None] | None = None) -> SustainedMeasurement:
    """Run ``call`` back to back for a sustained window, then an idle window as long (module docstring).

    ``clock_ns``, ``cpu_clock`` (process CPU seconds) and ``idle(seconds)`` default to the real
    ``perf_counter_ns``, ``process_time`` and ``sleep``; tests pass fakes.
    """
    clock = clock_ns or time.perf_counter_ns
    cpu_clock = cpu_clock or time.process_time
    idle = idle or time.sleep
    active_window = EnergyWindow(counter, clock_ns=clock)
    target_ns = int(max(window_s, active_window.min_window_s) * 1e9)
    cpu0 = cpu_clock()
    active_window.start()
    t0 = clock()
    calls = 0
    while clock() - t0 < target_ns:
        call()
        calls += 1
    active = active_window.stop()
    active_s = (clock() - t0) / 1e9
    cpu_s = cpu_clock() - cpu0
    cpu = _cpu_figures(cpu_s, active_s, calls, core_power_w)
    if active.kind != "measured":
        why = active.source
        return SustainedMeasurement(calls, active_s, cpu_s, EnergyEstimate.unavailable(_METHOD, why),
                                    _unavailable_power(_METHOD, why), _unavailable_power("idle baseline", why), *cpu)
    idle_window = EnergyWindow(counter, clock_ns=clock).start()
    i0 = clock()
    idle(active_s)
    idle_energy = idle_window.stop()
    idle_s = (clock() - i0) / 1e9
    if idle_energy.kind != "measured":
        why = f"idle baseline not measured: {idle_energy.source}"
        return SustainedMeasurement(calls, active_s, cpu_s, EnergyEstimate.unavailable(_METHOD, why),
                                    _unavailable_power(_METHOD, why), _unavailable_power("idle baseline", why), *cpu)
    p_idle = idle_energy.value / idle_s
    dynamic = active.value - p_idle * active_s
    source = (f"{counter.source}: {calls} calls in {active_s:.3f} s = {active.value:.4g} J, idle baseline "
              f"{p_idle:.4g} W over {idle_s:.3f} s with the model loaded, subtracted")
    return SustainedMeasurement(
        calls, active_s, cpu_s,
        EnergyEstimate(value=dynamic / calls, kind="measured", method=_METHOD, source=source),
        PowerFigure(value=dynamic / active_s, kind="measured", method=_METHOD + " (dynamic power)", source=source),
        PowerFigure(value=p_idle, kind="measured", method="idle baseline", source=source),
        *cpu)


_METHOD = "sustained replay, idle subtracted"


def _cpu_figures(cpu_s: float, active_s: float, calls: int, core_power_w: float
                 ) -> tuple[EnergyEstimate, PowerFigure]:
    method = "process CPU time x per-core power"
    source = (f"{cpu_s:.3f} CPU s over {calls} calls in {active_s:.3f} s x {core_power_w:g} W per core "
              f"(a stated assumption, not a measurement; +-100%)")
    if calls == 0 or active_s <= 0 or cpu_s <= 0:
        why = "no call completed in the window" if calls == 0 else "no process CPU time was recorded"
        return EnergyEstimate.unavailable(method, why), _unavailable_power(method, why)
    return (EnergyEstimate(value=cpu_s * core_power_w / calls, kind="modelled", method=method, source=source,
                           uncertainty=1.0),
            PowerFigure(value=cpu_s * core_power_w / active_s, kind="modelled", method=method, source=source))
