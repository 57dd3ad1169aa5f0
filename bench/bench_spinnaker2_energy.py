"""The SpiNNaker2 row of the platform table on the py-spinnaker2 test double, against the paper.

    python bench/bench_spinnaker2_energy.py [--episodes 1]

Converts the shipped CartPole and Acrobot checkpoints in the spinnaker2 timing mode, benches each
on the ``spinnaker2`` backend driving the test double of py-spinnaker2 (tests/fake_spinnaker2.py;
no chip or simulator needed) and prints the modelled energy and latency per inference beside the
paper's table (Arfa, Vogginger, Mayr 2025: 6 mJ / 0.020 s CartPole, 10 mJ / 0.030 s Acrobot), with
the ratio. The target is agreement within 15 % for both tasks. The measured latency is the double's
host time per call, not the chip's.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

PAPER = {"cartpole": (6e-3, 0.020), "acrobot": (10e-3, 0.030)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1)
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import fake_spinnaker2

    fake_spinnaker2.install(None)
    from dsqn_converters import convert_checkpoint
    from dsqn_sdk.format import write_qsnn
    from dsqn_sdk.models import shipped_model_path
    from dsqn_sdk.platform_table import run_bench
    from dsqn_sdk.platform_table.report import si

    print("| task | energy/inf (modelled) | paper | ratio | latency/inf (modelled) | paper | spinnaker2-ops / calibrated | "
          "reward |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        for task, (paper_j, paper_s) in PAPER.items():
            model, _, _ = convert_checkpoint(shipped_model_path(task).with_suffix(".pt"), timing_mode="spinnaker2")
            path = write_qsnn(model, Path(tmp) / f"{task}.qsnn")
            row = run_bench(path, ["spinnaker2"], episodes=args.episodes, warmup=1).rows[0]
            head = row.headline.per_inference
            ops = next(e.per_inference for e in row.energy if e.per_inference.method.startswith("spinnaker2-ops"))
            lat = row.latency.modelled_per_inference
            print(f"| {task} | {si(head)} | {paper_j * 1e3:g} mJ | {head.value / paper_j:.2f} | {si(lat)} | "
                  f"{paper_s * 1e3:g} ms | {ops.value / head.value:.2%} | {row.reward_mean:g} |")


if __name__ == "__main__":
    main()
