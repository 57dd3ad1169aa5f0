#!/usr/bin/env python3
"""Run every hostile .qsnn input of tests/attacks through the qsnn commands; print exit code, error code,
wall time and peak RSS (the command and its child processes) per case, as a Markdown table.

    nice -n 10 .venv/bin/python scripts/attack_report.py
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "attacks"))

from hostile import HANG, QSNN_BOMBS, qsnn  # noqa: E402

COMMANDS = {
    "check": lambda p, d: ["check", str(p)],
    "inspect": lambda p, d: ["inspect", str(p)],
    "run": lambda p, d: ["run", str(p), "--episodes", "1"],
    "export-nir": lambda p, d: ["export-nir", str(p), "-o", str(d / "out.nir")],
}


def main() -> int:
    rows = []
    worst_wall = worst_rss = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cases = {name: build(folder) for name, (build, _code) in QSNN_BOMBS.items()}
        cases["vlen heap hang (fuzz-found)"] = HANG
        for name, path in cases.items():
            for command, args in COMMANDS.items():
                out = qsnn(*args(path, folder), cwd=folder, timeout=120)
                codes = sorted(set(re.findall(r"QSNN-E\d{3}", out.stdout + out.stderr)))
                rows.append(f"| {name} | {command} | {out.rc} | {' '.join(codes) or '-'} | {out.wall_s:.2f} | "
                            f"{out.peak_rss_mb:.0f} |")
                worst_wall, worst_rss = max(worst_wall, out.wall_s), max(worst_rss, out.peak_rss_mb)
    print("| input | command | exit | codes | wall s | peak RSS MB |")
    print("|---|---|---|---|---|---|")
    print("\n".join(rows))
    print(f"\nworst wall {worst_wall:.2f} s, worst peak RSS {worst_rss:.0f} MB over {len(rows)} runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
