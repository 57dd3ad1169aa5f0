#!/usr/bin/env python3
"""The paper's numbers beside a run of examples/reproduce_paper.sh, as Markdown on stdout.

    python examples/paper_table.py OUT_DIR

OUT_DIR holds one folder per task (CartPole-v0, Acrobot-v1) with the JSON reports of the steps:
train.json, convert.json, run-converted.json, tune.json, run.json and bench.json, and
checkpoint.txt (the checkpoint that was converted). The paper's figures are Arfa, Vogginger, Mayr,
"Hardware-Aware Fine-Tuning of Spiking Q-Networks on the SpiNNaker2 Neuromorphic Platform",
arXiv:2507.23562 (2025): the rewards of its Section IV-A and Table III, and the latency, power and
energy of Table III (SpiNNaker2 and an Nvidia GTX 1650).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, ValidationError

from dsqn_sdk.json_reports import REPORTS
from dsqn_sdk.units import si

CITATION = ('Arfa, Vogginger, Mayr, "Hardware-Aware Fine-Tuning of Spiking Q-Networks on the SpiNNaker2 '
            'Neuromorphic Platform", arXiv:2507.23562 (2025)')


@dataclass(frozen=True)
class PaperPlatform:
    """One platform column of the paper's Table III for one task."""

    name: str
    reward: float
    duration_s: float
    power_w: float
    energy_j: float


@dataclass(frozen=True)
class PaperTask:
    env_id: str
    lambda_: float
    platforms: tuple[PaperPlatform, ...]


PAPER = (
    PaperTask("CartPole-v0", 3, (PaperPlatform("SpiNNaker2", 200, 0.020, 0.335, 0.006),
                                 PaperPlatform("GTX 1650", 200, 0.0197, 7.39, 0.145))),
    PaperTask("Acrobot-v1", 32, (PaperPlatform("SpiNNaker2", -67, 0.030, 0.333, 0.010),
                                 PaperPlatform("GTX 1650", -75, 0.0440, 7.29, 0.321))),
)

STEPS = {"train": "train", "convert": "convert", "run-converted": "run", "tune": "tune", "run": "run",
         "bench": "bench"}
"""report file stem -> the qsnn command whose --json document it is"""


class ReportError(Exception):
    """A step's report is missing or not the document its command writes."""


def load_reports(task_dir: Path) -> dict[str, BaseModel]:
    """Every step's report of one task, each validated against its command's JSON model."""
    reports = {}
    for stem, command in STEPS.items():
        path = task_dir / f"{stem}.json"
        try:
            reports[stem] = REPORTS[command].model_validate(json.loads(path.read_text(encoding="utf-8")))
        except FileNotFoundError:
            raise ReportError(f"{path}: missing (did the '{command}' step run?)") from None
        except (json.JSONDecodeError, ValidationError) as exc:
            first = str(exc).splitlines()[0]
            raise ReportError(f"{path}: not a qsnn {command} --json report ({first})") from None
    return reports


def _cell(fig) -> str:
    return "unavailable" if fig.value is None else si(fig.value, fig.unit)


def _reward(run) -> str:
    s = run.summary
    return f"{s.mean_reward:.1f} ± {s.std_reward:.1f} ({s.episodes} episodes)"


def reward_row(task: PaperTask, reports: dict[str, BaseModel], checkpoint: str) -> str:
    paper = " / ".join(f"{p.reward:g}" for p in task.platforms)
    agreement = (reports["convert"].fidelity or {}).get("action_agreement")
    trained_here = Path(checkpoint) == Path(reports["train"].output)
    source = f"`{Path(checkpoint).name}` ({'trained here' if trained_here else 'shipped'})"
    return (f"| {task.env_id} | {task.lambda_:g} | {paper} | {_reward(reports['run-converted'])} | "
            f"{_reward(reports['run'])} | {'-' if agreement is None else f'{agreement:.1%}'} | {source} |")


def training_row(task: PaperTask, train) -> str:
    return (f"| {task.env_id} | {train.episodes} | {train.steps} | {train.cpu_s:.0f} s | {train.best_eval_mean} "
            f"(episode {train.best_eval_episode}) | `{Path(train.output).name}` |")


def platform_rows(task: PaperTask, bench) -> list[str]:
    rows = [f"| {task.env_id} | {p.name} | paper, Table III | {p.reward:g} | {si(p.duration_s, 's')} | "
            f"{si(p.power_w, 'W')} | {si(p.energy_j, 'J')} | the paper's measurement |" for p in task.platforms]
    for r in bench.rows:
        if r.status != "ok":
            rows.append(f"| {task.env_id} | {r.backend} | this run | failed: {r.error} | | | | |")
            continue
        head = r.headline
        rows.append(f"| {task.env_id} | {r.backend} | this run, qsnn bench | {r.reward_mean:.4g} ({len(r.rewards)} ep.) | "
                    f"{_cell(r.latency.per_inference_median)} | {_cell(head.power)} | {_cell(head.per_inference)} | "
                    f"{head.per_inference.kind}: {head.per_inference.method} |")
    return rows


def table(out: Path) -> str:
    rewards, training, platforms = [], [], []
    for task in PAPER:
        task_dir = out / task.env_id
        reports = load_reports(task_dir)
        checkpoint_file = task_dir / "checkpoint.txt"
        checkpoint = checkpoint_file.read_text(encoding="utf-8").strip() if checkpoint_file.exists() else "?"
        rewards.append(reward_row(task, reports, checkpoint))
        training.append(training_row(task, reports["train"]))
        platforms += platform_rows(task, reports["bench"])
    return "\n".join([
        "# The paper's numbers beside this run", "",
        f"Paper: {CITATION}. Rewards: its Section IV-A and Table III; latency, power and energy: Table III.",
        "This run: the JSON reports in this folder (emulator rewards on the same env seeds before and after",
        "tuning; the conversion uses the paper's formula: per-layer max, floor rounding).", "",
        "## Reward", "",
        "| task | λ | paper: SpiNNaker2 / GTX 1650 | converted | converted and tuned | action agreement "
        "(conversion) | checkpoint converted |",
        "|---|---|---|---|---|---|---|", *rewards, "",
        "## Training (`qsnn train --preset`)", "",
        "| task | episodes | steps | CPU | best greedy mean | checkpoint |", "|---|---|---|---|---|---|",
        *training, "",
        "## Platform", "",
        "Per inference (one environment step), as `qsnn bench` reports it; the paper's figures are those of its",
        "Table III.", "",
        "| task | platform | source | reward | latency | power | energy | energy kind |",
        "|---|---|---|---|---|---|---|---|", *platforms, ""])


def main() -> None:
    if len(sys.argv) != 2:
        sys.exit("usage: python examples/paper_table.py OUT_DIR")
    try:
        print(table(Path(sys.argv[1])))
    except ReportError as exc:
        sys.exit(f"paper_table: {exc}")


if __name__ == "__main__":
    main()
