"""One interface: every command's options checked against one table of shared options.

An option name used by two or more commands means the same thing everywhere: the same names
(short and long), the same kind of value and the same default. The table
(dsqn_sdk.cli.shared_options.SHARED) is the single statement of that; a new command or option that
reuses a name must match it, and a name that two commands share must be listed there.
"""

from __future__ import annotations

import json
import warnings

import click
import pytest
from click.testing import CliRunner

from dsqn_sdk.cli.main import COMMANDS, cli
from dsqn_sdk.cli.shared_options import ANY, OLD_SPELLINGS, SHARED
from dsqn_sdk.env_vars import ENV_VARS, PREFIX, env_value


def _commands() -> dict[str, click.Command]:
    return {name: cli.get_command(click.Context(cli), name) for name in COMMANDS}


def _visible_options(cmd: click.Command) -> list[click.Option]:
    return [p for p in cmd.params if isinstance(p, click.Option) and not p.hidden and p.name != "help"]


def _default(opt: click.Option):
    d = opt.default
    if type(d).__name__ == "Sentinel" or d is None:  # click >= 8.3 marks "no default" with a sentinel
        return False if opt.is_flag else None
    return d


def _kind(opt: click.Option) -> str:
    t = opt.type
    if opt.is_flag:
        return "flag"
    if isinstance(t, click.Choice):
        return "choice:" + "|".join(sorted(t.choices))
    if isinstance(t, click.IntRange):
        return f"int>={t.min}" if t.max is None else f"int {t.min}..{t.max}"
    if isinstance(t, click.types.IntParamType):
        return "int"
    if isinstance(t, click.types.FloatParamType):
        return "float"
    if isinstance(t, click.Path):
        return "path"
    return "text"


def test_every_command_loads_and_prints_help():
    runner = CliRunner()
    for name, cmd in _commands().items():
        assert cmd.callback is not None and cmd.name == name
        r = runner.invoke(cli, [name, "--help"], prog_name="qsnn")
        assert r.exit_code == 0, (name, r.output)
        assert r.output.startswith(f"Usage: qsnn {name}")


@pytest.mark.parametrize("name", list(COMMANDS))
def test_shared_options_have_one_name_kind_and_default(name):
    cmd = _commands()[name]
    for opt in _visible_options(cmd):
        longest = max(opt.opts, key=len)
        shared = SHARED.get(longest)
        if shared is None:
            continue
        assert tuple(sorted(opt.opts + opt.secondary_opts)) == tuple(sorted(shared.names)), (name, opt.opts)
        kind = _kind(opt)
        if shared.kind == "path":
            assert kind in ("path", "text"), (name, longest, kind)
        else:
            assert kind == shared.kind, (name, longest, kind, shared.kind)
        if ANY not in shared.defaults:
            assert _default(opt) in shared.defaults, (name, longest, _default(opt), shared.defaults)


def test_every_option_has_help_text():
    missing = [(name, opt.opts) for name, cmd in _commands().items() for opt in _visible_options(cmd) if not opt.help]
    assert not missing


def test_an_option_name_used_by_two_commands_is_in_the_shared_table():
    users: dict[str, set[str]] = {}
    for name, cmd in _commands().items():
        for opt in _visible_options(cmd):
            users.setdefault(max(opt.opts, key=len), set()).add(name)
    unlisted = {opt: sorted(cmds) for opt, cmds in users.items() if len(cmds) > 1 and opt not in SHARED}
    assert not unlisted, f"options shared by several commands but missing from SHARED: {unlisted}"


def test_old_spellings_are_hidden_everywhere():
    for name, cmd in _commands().items():
        for opt in _visible_options(cmd):
            assert not set(opt.opts) & set(OLD_SPELLINGS), (name, opt.opts)
        help_text = CliRunner().invoke(cli, [name, "--help"]).output
        for old in OLD_SPELLINGS:
            assert f"{old} " not in help_text, (name, old)


def test_unknown_option_suggests_the_closest_valid_one():
    r = CliRunner().invoke(cli, ["run", "cartpole", "--episode", "2"])
    assert r.exit_code == 2 and "--episodes" in r.output


def test_an_old_spelling_still_works_and_warns(tmp_path):
    # --generator (convert's old name for --encoding) reaches the converter: a bad file fails the same way,
    # and a usage error shows the option was parsed as --encoding's choice
    r = CliRunner().invoke(cli, ["convert", str(tmp_path / "missing.pt"), "--generator", "bogus"])
    assert r.exit_code == 2 and "bogus" in r.output
    r = CliRunner().invoke(cli, ["train", "--env", "CartPole-v0", "-o", str(tmp_path / "m.pt"),
                                 "--arch", "4,64,2", "--quiet"])
    assert r.exit_code == 2
    assert "--arch is deprecated" in r.output and "use --layer-sizes" in r.output
    assert "first size must be" in r.output  # the value arrived as --layer-sizes


def test_old_and_new_spelling_together_is_a_usage_error(tmp_path):
    r = CliRunner().invoke(cli, ["train", "--env", "CartPole-v0", "-o", str(tmp_path / "m.pt"),
                                 "--arch", "8,64,2", "--layer-sizes", "8,64,2", "--quiet"])
    assert r.exit_code == 2 and "give --layer-sizes only" in r.output


def test_old_quant_rounding_spelling_sets_rounding(tmp_path):
    from dsqn_sdk.cli.train_cmd import train_cmd

    ctx = train_cmd.make_context("train", ["--env", "CartPole-v0", "-o", "m.pt", "--quant-rounding", "nearest"])
    with ctx:
        seen = {}
        ctx.invoke = lambda callback, **kw: seen.update(kw)  # stop before training: look at the arguments
        train_cmd.invoke(ctx)
    assert seen["quant_rounding"] == "nearest"
    ctx = train_cmd.make_context("train", ["--env", "CartPole-v0", "-o", "m.pt"])
    with ctx:
        seen.clear()
        ctx.invoke = lambda callback, **kw: seen.update(kw)
        train_cmd.invoke(ctx)
    assert seen["quant_rounding"] == "floor"  # the default is convert's: the paper's formula


def test_nir_commands_take_output_as_an_option(tmp_path):
    from dsqn_sdk.models import shipped_model_path

    out = tmp_path / "cp.nir"
    r = CliRunner().invoke(cli, ["export-nir", str(shipped_model_path("cartpole")), "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["output"] == str(out) and out.exists()
    r = CliRunner().invoke(cli, ["import-nir", str(out), "-o", str(tmp_path / "back.qsnn")])
    assert r.exit_code == 0 and (tmp_path / "back.qsnn").exists()
    r = CliRunner().invoke(cli, ["import-nir", str(out), str(tmp_path / "old.qsnn")])
    assert r.exit_code == 0 and "the OUTPUT argument is deprecated" in r.output


def test_environment_variables_share_one_prefix(monkeypatch):
    assert all(name.startswith(PREFIX) for name in ENV_VARS)
    monkeypatch.delenv("QSNN_EMULATOR_ENGINE", raising=False)
    monkeypatch.setenv("DSQN_EMULATOR_ENGINE", "numpy")
    with pytest.warns(FutureWarning, match="use QSNN_EMULATOR_ENGINE"):
        assert env_value("QSNN_EMULATOR_ENGINE") == "numpy"
    monkeypatch.setenv("QSNN_EMULATOR_ENGINE", "numba")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert env_value("QSNN_EMULATOR_ENGINE") == "numba"  # the new name wins, silently


def test_the_emulator_reads_the_prefixed_engine_variable(monkeypatch):
    from dsqn_backends.emulator import EmulatorBackend

    monkeypatch.setenv("QSNN_EMULATOR_ENGINE", "numpy")
    assert EmulatorBackend().engine == "numpy"
