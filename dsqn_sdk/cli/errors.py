"""How every ``qsnn`` sub-command ends on bad input: one line on stderr and an exit code."""

from __future__ import annotations

import sys
from typing import NoReturn

import click

EXIT_INVALID = 1
"""invalid input data: a bad file, a model a backend cannot run, a failed check"""
EXIT_USAGE = 2
"""a usage error: a bad option value, an unknown name"""


def fail(message: str, code: int) -> NoReturn:
    """Print ``error: message`` to stderr and exit with ``code``."""
    click.echo(f"error: {message}", err=True)
    sys.exit(code)
