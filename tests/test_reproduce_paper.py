"""examples/reproduce_paper.sh: the paper's pipeline end to end (--quick), its table, and its refusals."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dsqn_sdk.json_reports import REPORTS

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "examples" / "reproduce_paper.sh"
TASKS = ("CartPole-v0", "Acrobot-v1")
STEPS = {"train": "train", "convert": "convert", "run-converted": "run", "tune": "tune", "run": "run",
         "bench": "bench"}


def _run(*args, timeout=60):
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "OMP_NUM_THREADS": "1"}
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, env=env, timeout=timeout)


@pytest.mark.slow
def test_quick_pipeline_writes_every_report_and_the_table(tmp_path):
    out = tmp_path / "run"
    proc = _run("--quick", "--out", str(out), timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for task in TASKS:
        for stem, command in STEPS.items():
            report = json.loads((out / task / f"{stem}.json").read_text(encoding="utf-8"))
            REPORTS[command].model_validate(report)  # each is its command's --json document
        assert (out / task / "tuned.qsnn").is_file()
        convert = json.loads((out / task / "convert.json").read_text(encoding="utf-8"))
        assert convert["settings"]["lambda"][0] == {"CartPole-v0": 3, "Acrobot-v1": 32}[task]
        bench = json.loads((out / task / "bench.json").read_text(encoding="utf-8"))
        assert [r["backend"] for r in bench["rows"]] == ["emulator", "torch"]
    assert not list(out.rglob("*.partial"))
    table = (out / "paper_table.md").read_text(encoding="utf-8")
    assert table == proc.stdout
    assert "arXiv:2507.23562" in table
    sections = {part.split("\n", 1)[0]: part for part in table.split("\n## ")[1:]}
    assert list(sections) == ["Reward", "Training (`qsnn train --preset`)", "Platform"]
    reward_rows = _task_rows(sections["Reward"])
    assert len(reward_rows) == 2 and "| 3 | 200 / 200 |" in reward_rows[0] and "| 32 | -67 / -75 |" in reward_rows[1]
    run = json.loads((out / "CartPole-v0" / "run.json").read_text(encoding="utf-8"))
    assert f"{run['summary']['mean_reward']:.1f}" in reward_rows[0]  # the table reads the reports
    for figure in ("20 ms", "6 mJ", "335 mW", "145 mJ", "7.39 W", "30 ms", "10 mJ", "321 mJ"):  # Table III
        assert figure in table, figure
    platform_rows = _task_rows(sections["Platform"])
    assert len(platform_rows) == 8 and sum("this run, qsnn bench" in r for r in platform_rows) == 4
    assert len(_task_rows(sections["Training (`qsnn train --preset`)"])) == 2


def _task_rows(section: str) -> list[str]:
    return [line for line in section.splitlines() if line.startswith(tuple(f"| {t} |" for t in TASKS))]


def test_an_existing_non_empty_out_folder_is_refused_without_force(tmp_path):
    keep = tmp_path / "notes.txt"
    keep.write_text("mine", encoding="utf-8")
    proc = _run("--quick", "--out", str(tmp_path))
    assert proc.returncode == 2
    assert "not empty" in proc.stderr and "--force" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"] and keep.read_text() == "mine"


def test_an_unknown_option_is_refused():
    proc = _run("--fast")
    assert proc.returncode == 2 and "unknown option --fast" in proc.stderr


def test_the_table_names_a_missing_report(tmp_path):
    (tmp_path / "CartPole-v0").mkdir()
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "paper_table.py"), str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert proc.stderr.strip().startswith("paper_table: ") and "train.json: missing" in proc.stderr
