"""The lazy ``qsnn`` group: a command whose module cannot load fails in one line, exit 1."""

from __future__ import annotations

from click.testing import CliRunner

from dsqn_sdk.cli import main


def test_a_command_whose_module_cannot_be_imported_reports_why(monkeypatch):
    monkeypatch.setitem(main.COMMANDS, "inspect", "dsqn_sdk.cli.no_such_module:inspect_cmd")
    result = CliRunner().invoke(main.cli, ["inspect", "x.qsnn"])
    assert result.exit_code == 1
    assert "command 'inspect' is not available: ModuleNotFoundError" in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
