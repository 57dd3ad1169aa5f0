"""bench/bench_peers.py's report: ratios, verdicts and the closed-loop step split from given figures.

The script sets thread and XLA variables when imported, so it is imported in a child process.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "bench"

PRINT_TABLE = """
import json, sys
sys.path.insert(0, sys.argv[1])
import bench_peers
print("\\n".join(bench_peers.table(json.loads(sys.argv[2]))))
"""


def report(results: dict) -> list[str]:
    done = subprocess.run([sys.executable, "-c", PRINT_TABLE, str(BENCH), json.dumps(results)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.splitlines()


def loop_results(emulator_per_s: float, jax_per_s: float) -> dict:
    return {"loop": {
        "1_env": {"emulator": 40_000.0, "JAX LIF": 4_000.0},
        "256_env": {"emulator": emulator_per_s, "JAX LIF": jax_per_s},
        "1_env_step_split": {"emulator": {"step_s": 25e-6, "inference_s": 2e-6},
                             "JAX LIF": {"step_s": 250e-6, "inference_s": 150e-6}},
        "256_env_step_split": {"emulator": {"step_s": 500e-6, "inference_s": 300e-6},
                               "JAX LIF": {"step_s": 1000e-6, "inference_s": 750e-6}},
    }}


def row(lines: list[str], *parts: str) -> str:
    found = [line for line in lines if all(p in line for p in parts)]
    assert len(found) == 1, (parts, lines)
    return found[0]


def test_the_256_env_loop_ratio_and_its_verdict():
    lines = report(loop_results(480_000.0, 240_000.0))
    assert "| 2.00x | NOT MET (>= 3) |" in row(lines, "256 envs (env steps/s)", "JAX LIF")
    assert "met (>= 250,000)" in row(lines, "256 envs (env steps/s)", "| emulator |")
    lines = report(loop_results(720_000.0, 240_000.0))
    assert "| 3.00x | met (>= 3) |" in row(lines, "256 envs (env steps/s)", "JAX LIF")


def test_the_step_split_shows_the_rest_and_the_inference_only_ratio():
    lines = report(loop_results(480_000.0, 240_000.0))
    jax = row(lines, "| 256 envs | JAX LIF |")
    assert "| 1,000.0 us | 750.0 us | 250.0 us | 2.50x |" in jax
    emulator = row(lines, "| 256 envs | emulator |")
    assert "| 500.0 us | 300.0 us | 200.0 us |  |" in emulator
    assert "| 75.00x |" in row(lines, "| 1 env | JAX LIF |")


PIN = """
import os, sys
sys.path.insert(0, sys.argv[1])
import bench_peers
allowed = sorted(os.sched_getaffinity(0))
assert bench_peers.pin_to_cpu("any") == "not pinned to a CPU" and sorted(os.sched_getaffinity(0)) == allowed
try:
    bench_peers.pin_to_cpu("99999")
except SystemExit as exc:
    print("refused:", exc)
assert sorted(os.sched_getaffinity(0)) == allowed
print(bench_peers.pin_to_cpu("first"), sorted(os.sched_getaffinity(0)), allowed[0])
"""


def test_the_benchmark_pins_itself_to_one_allowed_cpu_and_refuses_another():
    done = subprocess.run([sys.executable, "-c", PIN, str(BENCH)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    refused, pinned = done.stdout.splitlines()
    assert refused.startswith("refused: --cpu 99999: give 'first', 'any' or one of the CPUs this process may use:")
    cpu = pinned.split()[-1]
    assert pinned == f"pinned to CPU {cpu} [{cpu}] {cpu}"


def test_the_report_shows_how_many_cores_each_batched_implementation_kept_busy():
    cartpole = {"shape": [8, 64, 64, 2], "T_sim": 10, "batch": 10_000,
                "batch1_s": {"emulator": 4e-6, "JAX LIF": 120e-6},
                "batch_s": {"emulator": 0.01, "JAX LIF": 0.025},
                "batch_cores": {"emulator": 1.0, "JAX LIF": 1.953}}
    lines = report({"cartpole": cartpole})
    assert "| cartpole | emulator 1.00, JAX LIF 1.95 |" in lines
    assert "| 2.50x | met (>= 2) |" in row(lines, "batch 10,000 (inferences/s)", "JAX LIF")
    cartpole.pop("batch_cores")   # figures written before the column existed
    assert not any("process CPU time" in line for line in report({"cartpole": cartpole}))


def test_the_loop_report_shows_the_env_share_and_the_inference_the_target_needs():
    results = loop_results(480_000.0, 240_000.0)
    results["loop"]["256_env_vector_step_s"] = 120e-6
    line = row(report(results), "gymnasium's vectorised CartPole step alone")
    # emulator step 500 us, of it 300 us inference: 200 us outside; the JAX LIF's step 1,000 us
    assert "takes 120.0 us of the emulator step's 200.0 us outside inference" in line
    assert "at most 133.3 us (measured 300.0 us)" in line   # 1,000 / 3 - 200
    assert "would give 5.00x" in line


def test_the_loop_report_leaves_the_bound_out_without_the_env_step_figure():
    assert not [line for line in report(loop_results(480_000.0, 240_000.0)) if "step alone" in line]


def test_the_silent_input_row_gives_the_emulators_rate_and_its_share_of_the_real_batch():
    shape = {"shape": [8, 64, 64, 2], "T_sim": 10, "batch": 10_000,
             "batch1_s": {"emulator": 4e-6, "JAX LIF": 40e-6},
             "batch_s": {"emulator": 0.01, "JAX LIF": 0.025},
             "silent_batch_s": {"emulator": 0.01, "silent": 0.007}}
    line = row(report({"cartpole": shape}), "silent input (no spikes)")
    assert "| emulator | 1,428,571 /s |" in line   # 10,000 / 0.007 s
    assert "70% of the time of the batch above" in line


def test_the_loop_bound_is_left_out_when_the_inference_covers_the_whole_step():
    results = loop_results(480_000.0, 240_000.0)
    results["loop"]["256_env_vector_step_s"] = 120e-6
    results["loop"]["256_env_step_split"]["emulator"] = {"step_s": 300e-6, "inference_s": 300e-6}
    line = row(report(results), "gymnasium's vectorised CartPole step alone")
    assert "takes 120.0 us; the emulator's reported inference covers its whole step, so no bound" in line


def test_a_count_below_one_is_refused_with_one_usage_line():
    for option, value in (("--vector-steps", "0"), ("--batch", "-5"), ("--repeats", "many")):
        done = subprocess.run([sys.executable, str(BENCH / "bench_peers.py"), option, value],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 2
        assert f"argument {option}: must be a positive integer, not '{value}'" in done.stderr
        assert "Traceback" not in done.stderr
