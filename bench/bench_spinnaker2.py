"""SpiNNaker2 backend: chip runs of a closed loop and of a tune, batched vs one copy per run; the
lock-step tune vs one candidate at a time on the emulator. Side by side, in one process.

    python bench/bench_spinnaker2.py [--double] [--episodes 32] [--repeats 3] [--seconds-per-run 3]

Part 1 runs the shipped ``cartpole-s2`` model for ``episodes`` episodes on the spinnaker2 backend,
once with ``num_envs = episodes`` (network copies side by side, as many per chip run as fit) and once
one episode at a time, and prints the number of ``hw.run`` calls, the measured host time and the
chip time of each, their ratio, and the wall time they would take at ``seconds-per-run`` per run
(the host cost py-spinnaker2 has per run on a chip). It uses py-spinnaker2 when installed (its
simulator, or a chip with $QSNN_SPINNAKER2_IP), else ``--double`` runs the project's test double
of py-spinnaker2 (tests/fake_spinnaker2.py), whose host times say nothing about a chip.

Part 2 counts the runs of the default 2-layer tune of ``cartpole-s2`` (``qsnn tune --dry-run``),
and times the same tune on the emulator in lock-step (every candidate x episode of a sweep in one
vector env, the default) against one candidate at a time through ``run_model``, ``repeats`` times
interleaved, medians kept; it says whether both chose the same.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from dsqn_sdk.format import read_qsnn  # noqa: E402
from dsqn_sdk.models import shipped_model_path  # noqa: E402
from dsqn_sdk.runner import run_model  # noqa: E402
from dsqn_sdk.tuning import DEFAULT_SCALES, best_scale, plan_tuning, tune_thresholds, with_threshold_scale  # noqa: E402


def per_candidate_tune(model, backend: str, episodes: int = 5, seed: int = 0) -> list[float]:
    """The sweep one candidate at a time through run_model (what the lock-step tune replaces)."""
    chosen, current = [], model
    for k in (0, 1):
        means = [run_model(with_threshold_scale(current, k, s), backend, episodes=episodes, seed=seed)
                 .summary.mean_reward for s in DEFAULT_SCALES]
        chosen.append(best_scale(list(DEFAULT_SCALES), means))
        current = with_threshold_scale(current, k, chosen[-1])
    return chosen


def part_closed_loop(episodes: int, seconds_per_run: float, double: bool) -> None:
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    rows = []
    for label, num_envs in (("batched", episodes), ("one copy per run", 1)):
        be = SpiNNaker2Backend()
        t0 = time.perf_counter()
        report = run_model("cartpole-s2", be, episodes=episodes, num_envs=num_envs)
        wall = time.perf_counter() - t0
        runs = report.backend_runs
        rows.append((label, runs, wall, [e.reward for e in report.episodes]))
    print(f"part 1: cartpole-s2, {episodes} episodes on spinnaker2 ({'test double' if double else 'py-spinnaker2'})")
    for label, runs, wall, _ in rows:
        print(f"  {label:<17} runs {runs['runs']:>6.0f}  copies/run {runs['copies_per_run']:>4.0f}  host "
              f"{runs['host_s_total']:8.2f} s  chip {runs['chip_s_total']:7.2f} s  wall {wall:7.2f} s  "
              f"at {seconds_per_run:g} s/run: {runs['runs'] * seconds_per_run / 60:8.1f} min")
    print(f"  runs ratio {rows[1][1]['runs'] / rows[0][1]['runs']:.1f}x; same rewards: {rows[0][3] == rows[1][3]}")


def part_tune(repeats: int, seconds_per_run: float) -> None:
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    model = read_qsnn(shipped_model_path("cartpole-s2"))
    plan = plan_tuning(model, SpiNNaker2Backend(), seconds_per_run=seconds_per_run)
    print(f"part 2: default tune of cartpole-s2: at most {plan.runs} chip runs ({plan.copies_per_run} copies per "
          f"run), about {plan.estimated_s / 60:.0f} min at {seconds_per_run:g} s/run")
    lock, single, same = [], [], []
    run_model(model, "emulator", episodes=1)   # compile and load once, outside the timings
    for _ in range(repeats):
        t0 = time.perf_counter()
        _, records = tune_thresholds(model, "emulator")
        lock.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        chosen = per_candidate_tune(model, "emulator")
        single.append(time.perf_counter() - t0)
        same.append(chosen == [r.chosen for r in records])
    lm, sm = statistics.median(lock), statistics.median(single)
    print(f"  emulator, median of {repeats}: lock-step {lm:.2f} s, one candidate at a time {sm:.2f} s, "
          f"ratio {sm / lm:.2f}x; same choices: {all(same)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--double", action="store_true", help="run on the py-spinnaker2 test double")
    ap.add_argument("--episodes", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seconds-per-run", type=float, default=3.0)
    args = ap.parse_args()
    if args.double:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        import fake_spinnaker2

        fake_spinnaker2.install(None)
    print(f"{platform.node()}: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"python {platform.python_version()}, load {os.getloadavg()[0]:.2f}")
    part_closed_loop(args.episodes, args.seconds_per_run, args.double)
    part_tune(args.repeats, args.seconds_per_run)


if __name__ == "__main__":
    main()
