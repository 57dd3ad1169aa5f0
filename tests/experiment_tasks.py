"""Small job tasks for the experiment-engine tests (imported by worker processes by module name)."""

from __future__ import annotations

import os
import time


def square(*, x: int, delay_s: float = 0.0, fail_at: int | None = None) -> dict:
    """x squared; raises for x == fail_at; sleeps delay_s first (to be killed midway)."""
    if delay_s:
        time.sleep(delay_s)
    if x == fail_at:
        raise ValueError(f"point {x} is broken")
    return {"x": x, "square": x * x}


def where_imported(*, x: int) -> dict:
    """The file the worker imported dsqn_sdk from, and whether PYTHONSAFEPATH was set."""
    import dsqn_sdk

    return {"x": x, "dsqn_sdk": dsqn_sdk.__file__, "safe_path": os.environ.get("PYTHONSAFEPATH")}


def square_grouped(*, x: int, fail_at: int | None = None) -> dict:
    """x squared, with a batched form that also says which xs shared its call."""
    return square_group([{"x": x, "fail_at": fail_at}])[0]


def square_group(calls: list[dict]) -> list[dict]:
    xs = [c["x"] for c in calls]
    if any(c.get("fail_at") in xs for c in calls):
        raise ValueError(f"a point of group {xs} is broken")
    return [{"x": x, "square": x * x, "group": xs} for x in xs]


square_grouped.batched = square_group
