"""Checks shared by the command-line tests."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from dsqn_sdk.cli.main import cli


def assert_refused(args: list[str], code: int, words: str, *outputs: Path) -> None:
    """``qsnn ARGS`` exits with ``code`` and a message containing ``words``, no traceback, and writes none of
    ``outputs``."""
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == code, r.output
    assert words in r.output and "Traceback" not in r.output
    for path in outputs:
        assert not Path(path).exists(), path
