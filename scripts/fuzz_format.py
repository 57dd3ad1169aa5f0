#!/usr/bin/env python3
"""Long fuzz run of the .qsnn reader: mutate the valid v1.0 fixtures, read each result.

Every case must end in a model or a QSNNFormatError; anything else -- another
exception, or the reader's last-resort 'internal reader error' issue -- is a
crash. Run outside the test suite, at low priority:

    nice -n 10 .venv/bin/python scripts/fuzz_format.py --cases 10000 --seed 0

Prints counts per outcome and exits 1 if there was any crash. Each case is
reproducible from (seed, case index).
"""

from __future__ import annotations

import argparse
import random
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path

from dsqn_sdk.format import QSNNFormatError, read_qsnn, write_qsnn
from dsqn_sdk.format.io import INTERNAL_ERROR_PREFIX
from dsqn_sdk.format.mutations import KINDS, mutate

FIXTURES = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "v1.0" / "valid"


def run_case(base: Path, work: Path, rng: random.Random) -> tuple[str, list[str]]:
    """Mutate a copy of ``base`` and read it; return (outcome, mutations)."""
    shutil.copyfile(base, work)
    kinds = [rng.choice(KINDS) for _ in range(rng.randint(1, 3))]
    done = mutate(work, kinds, rng)
    try:
        model = read_qsnn(work)
    except QSNNFormatError as exc:
        internal = [i for i in exc.issues if i.message.startswith(INTERNAL_ERROR_PREFIX)]
        if internal:
            return f"CRASH {internal[0].message}", done
        return f"error {exc.issues[0].code}", done
    # anything the reader accepts must also be writable and readable again
    out = work.with_suffix(".out.qsnn")
    write_qsnn(model, out)
    read_qsnn(out)
    return "model", done


class CaseTimeout(Exception):
    """A case ran longer than --case-timeout seconds (counted as a crash: a hang)."""


def _on_alarm(signum, frame):
    raise CaseTimeout("case exceeded its time limit")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--case-timeout", type=int, default=60, help="seconds before a case counts as a hang")
    args = parser.parse_args(argv)
    signal.signal(signal.SIGALRM, _on_alarm)
    bases = sorted(FIXTURES.glob("*.qsnn"))
    counts: Counter[str] = Counter()
    crashes: list[str] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "case.qsnn"
        for i in range(args.cases):
            rng = random.Random(f"{args.seed}:{i}")
            base = bases[i % len(bases)]
            signal.alarm(args.case_timeout)
            try:
                outcome, done = run_case(base, work, rng)
            except Exception as exc:  # noqa: BLE001 - this is what the fuzzer looks for
                outcome, done = f"CRASH {type(exc).__name__}: {exc}", ["(see traceback)"]
                crashes.append(f"case {i} base {base.name}: {traceback.format_exc()}")
            finally:
                signal.alarm(0)
            if outcome.startswith("CRASH"):
                crashes.append(f"case {i} base {base.name} mutations {done}: {outcome}")
                counts["crash"] += 1
            else:
                counts[outcome] += 1
    dt = time.perf_counter() - t0
    print(f"fuzz_format: {args.cases} cases, seed {args.seed}, {dt:.1f} s ({args.cases / dt:.0f} cases/s)")
    for outcome, n in sorted(counts.items(), key=lambda kv: -kv[1]):
        print(f"  {outcome:<18} {n}")
    print(f"crashes: {counts['crash']}")
    for line in crashes[:20]:
        print(line, file=sys.stderr)
    return 1 if counts["crash"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
