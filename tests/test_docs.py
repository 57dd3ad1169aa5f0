"""The documentation: the site builds with --strict, the CLI reference lists every option, the tutorial's
commands run as written, and the README stays a short front door whose links resolve."""

from __future__ import annotations

import html
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import click
import pytest

from dsqn_sdk.cli.main import COMMANDS, cli

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def _mkdocs() -> str:
    exe = shutil.which("mkdocs", path=str(BIN)) or shutil.which("mkdocs")
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("mkdocs is not installed: CI installs the 'docs' extra (bash scripts/setup)")
        pytest.skip("mkdocs is not installed (pip install -e '.[docs]')")
    return exe


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run([_mkdocs(), "build", "--strict", "--site-dir", str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def test_site_builds_strict_with_every_page(site):
    for page in ("index.html", "tutorial/index.html", "results/index.html", "reference/cli/index.html",
                 "reference/api/index.html", "reference/json/index.html", "reference/options/index.html",
                 "spec/qsnn-format/index.html", "changelog/index.html", "contributing/index.html",
                 "license/index.html", "howto/backend/index.html"):
        assert (site / page).is_file(), page


def test_cli_reference_lists_every_command_and_option(site):
    text = html.unescape((site / "reference/cli/index.html").read_text(encoding="utf-8"))
    ctx = click.Context(cli)
    for name in COMMANDS:
        cmd = cli.get_command(ctx, name)
        assert f'id="qsnn-{name}"' in text, name
        section = text.split(f'id="qsnn-{name}"', 1)[1].split('id="qsnn-', 1)[0]
        for p in cmd.params:
            if isinstance(p, click.Option) and not p.hidden:
                for opt in p.opts:
                    assert opt in section, (name, opt)


def test_api_reference_renders_the_library_entry_points(site):
    text = (site / "reference/api/index.html").read_text(encoding="utf-8")
    for name in ("read_qsnn", "write_qsnn", "run_model", "tune_thresholds", "finetune_weights", "plot_run", "convert_checkpoint",
                 "run_conformance", "Backend", "TrainConfig"):
        assert f"{name}" in text, name


def test_format_spec_is_the_specification_itself(site):
    text = (site / "spec/qsnn-format/index.html").read_text(encoding="utf-8")
    spec = (ROOT / "spec/qsnn-format.md").read_text(encoding="utf-8")
    for heading in re.findall(r"^## (.+)$", spec, flags=re.M):
        plain = re.sub(r"[`*]", "", heading)
        assert html.escape(plain, quote=False).split(" (")[0] in text, heading


def _tutorial_commands() -> list[str]:
    text = (ROOT / "docs/tutorial.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```console\n(.*?)```", text, flags=re.S)
    return [line[2:].strip() for block in blocks for line in block.splitlines() if line.startswith("$ ")]


def test_tutorial_has_commands_for_every_step():
    commands = [shlex.split(c)[1] for c in _tutorial_commands()]
    assert commands[:1] == ["train"]
    for step in ("train", "convert", "check", "inspect", "tune", "run", "backends", "conformance"):
        assert step in commands, step


def test_tutorial_commands_run_as_written(tmp_path):
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", "OMP_NUM_THREADS": "1"}
    for command in _tutorial_commands():
        args = shlex.split(command)
        assert args[0] == "qsnn", command
        proc = subprocess.run(args, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, f"{command}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    assert (tmp_path / "cartpole.qsnn").is_file() and (tmp_path / "cartpole-tuned.qsnn").is_file()
    assert (tmp_path / "figs" / "output_voltage.png").is_file() and (tmp_path / "traces.h5").is_file()


def test_readme_is_a_short_front_door_whose_links_resolve():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 150
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if not re.match(r"[a-z]+://", target):
            assert (ROOT / target).exists(), target
    for word in ("load average", "UTC", "session"):
        assert word not in text, word


def test_readme_quick_start_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "bash scripts/test" in readme and "bash scripts/run-demo" in readme
    ci = (ROOT / ".ci/run").read_text(encoding="utf-8").strip().splitlines()
    assert ci[-1] == "bash scripts/test"


@pytest.mark.parametrize("page", ["README.md", "docs/reference/api.md"])
def test_python_examples_run_as_written(page, tmp_path, monkeypatch):
    from dsqn_sdk.figures import pyplot

    blocks = re.findall(r"```python\n(.*?)```", (ROOT / page).read_text(encoding="utf-8"), flags=re.S)
    assert blocks, page
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        namespace: dict = {}
        exec(compile(code, page, "exec"), namespace)
        for fig in (namespace.get("figures") or {}).values():
            pyplot().close(fig)
    assert (tmp_path / "figs" / "output_voltage.png").exists() or page != "README.md"
