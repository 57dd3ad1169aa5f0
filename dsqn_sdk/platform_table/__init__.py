"""``qsnn bench``: the platform table (reward, latency, energy per backend) as a library call.

``run_bench(model, backends, episodes=..., seed=...)`` returns a :class:`BenchReport`; every energy
and power figure is labelled measured / modelled / unavailable with its method, never a bare 0.
"""

from .measure import DEFAULT_CORE_POWER_W, DEFAULT_WINDOW_S, SustainedMeasurement, host_counter, sustained_measurement
from .plots import plot_bench
from .report import BenchReport, BenchRow, EnergyFigures, Figure, LatencyFigures, Ratio
from .run import DEFAULT_WARMUP, BenchInputError, bench_backend, check_bench_inputs, run_bench

__all__ = [
    "DEFAULT_CORE_POWER_W", "DEFAULT_WARMUP", "DEFAULT_WINDOW_S", "BenchInputError", "BenchReport", "BenchRow",
    "EnergyFigures", "Figure", "LatencyFigures", "Ratio", "SustainedMeasurement", "bench_backend",
    "check_bench_inputs", "host_counter", "plot_bench", "run_bench", "sustained_measurement",
]
