"""Experiment-engine wall times: the default tune and the lambda sweep, 1 worker vs 2, side by side.

    python bench/bench_experiments.py [--skip-sweep] [--ray]

1. ``qsnn tune cartpole`` as a library call: the 2-stage default search (scales 0.5..1.5, 5
   episodes per candidate) on the emulator, with 1 and with 2 local workers (and on a local Ray with
   2 CPUs with ``--ray``); prints wall seconds, the ratio, and whether the records are identical.
   Target: <= 20 s with 2 workers on a 2-core machine.
2. ``qsnn sweep`` over lambda 1,2,3,8,16,32 x max per-layer,global on the shipped CartPole
   checkpoint, 20 episodes per point, 2 workers. Target: <= 3 min on 2 cores.

Each run starts from an empty journal (nothing resumed) and includes starting the workers. Prints
the machine, the load average before and after, and the versions.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def timed_tune(executor, scratch: Path, name: str):
    from dsqn_sdk.experiments.tuning_jobs import tune_on_engine
    from dsqn_sdk.models import shipped_model_path

    t0 = time.perf_counter()
    _, records = tune_on_engine(str(shipped_model_path("cartpole")), "emulator", journal=scratch / f"{name}.jsonl",
                                episodes=5, executor=executor)
    wall = time.perf_counter() - t0
    return wall, [(r.values, r.results, r.chosen) for r in records]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-sweep", action="store_true")
    parser.add_argument("--ray", action="store_true", help="also time the tune on a local Ray (num_cpus=2)")
    args = parser.parse_args()
    from importlib.metadata import version

    from dsqn_sdk.experiments import LocalExecutor, RayExecutor
    from dsqn_sdk.experiments.sweep import SweepSpec, run_sweep
    from dsqn_sdk.models import shipped_model_path

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, python "
          f"{platform.python_version()}, dsqn-sdk {version('dsqn-sdk')}, load before {load()}")
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        one_s, one = timed_tune(LocalExecutor(1), scratch, "one")
        with LocalExecutor(2) as two_workers:
            two_s, two = timed_tune(two_workers, scratch, "two")
        print(f"tune, 2 stages x 11 scales x 5 episodes, emulator: 1 worker {one_s:.1f} s, 2 workers {two_s:.1f} s "
              f"(ratio {one_s / two_s:.2f}); records identical: {one == two}; target <= 20 s with 2 workers: "
              f"{'met' if two_s <= 20 else 'MISSED'}")
        if args.ray:
            with RayExecutor(workers=2) as ray_ex:
                ray_s, on_ray = timed_tune(ray_ex, scratch, "ray")
            print(f"tune on a local Ray (2 CPUs, Ray start included in nothing: started before): {ray_s:.1f} s; "
                  f"records identical to local: {on_ray == one}")
        if not args.skip_sweep:
            spec = SweepSpec(checkpoint=str(shipped_model_path("cartpole").with_suffix(".pt")),
                             lambdas=[1, 2, 3, 8, 16, 32], max_modes=["per-layer", "global"], episodes=20)
            t0 = time.perf_counter()
            with LocalExecutor(2) as two_workers:
                result = run_sweep(spec, scratch / "sweep", two_workers)
            wall = time.perf_counter() - t0
            print(f"sweep, 6 lambdas x 2 max modes x 20 episodes on cartpole.pt, 2 workers: {wall:.1f} s for "
                  f"{len(result.points)} points ({len(result.failed)} failed); target <= 180 s: "
                  f"{'met' if wall <= 180 else 'MISSED'}")
    print(f"load after {load()}")


if __name__ == "__main__":
    main()
