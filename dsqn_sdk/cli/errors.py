"""How every ``qsnn`` sub-command ends on bad input: one line on stderr and an exit code."""

from __future__ import annotations

import sys
from typing import Any, NoReturn

import click

EXIT_INVALID = 1
"""invalid input data: a bad file, a model a backend cannot run, a failed check"""
EXIT_USAGE = 2
"""a usage error: a bad option value, an unknown name"""


def terminal_safe(text: object) -> str:
    """``text`` with control characters (ESC sequences, newlines, NUL, C1 controls) shown as escapes.

    Text that comes from a file (a model name, an HDF5 path) must never reach a terminal raw.
    """
    s = str(text)
    if s.isprintable():
        return s
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in s)


def terminal_safe_tree(value: Any) -> Any:
    """Every string in a JSON-like tree made :func:`terminal_safe`."""
    if isinstance(value, str):
        return terminal_safe(value)
    if isinstance(value, dict):
        return {terminal_safe(k): terminal_safe_tree(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [terminal_safe_tree(v) for v in value]
    return value


def fail(message: str, code: int) -> NoReturn:
    """Print ``error: message`` to stderr (control characters escaped) and exit with ``code``."""
    click.echo(f"error: {terminal_safe(message)}", err=True)
    sys.exit(code)
