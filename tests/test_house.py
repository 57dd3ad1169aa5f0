"""The layout rules of CONTRIBUTING.md ("The map of the house"), checked on the import graph and the sources.

The graph is grimp's, built from the installed packages with every import statement counted, those inside
functions included (only ``if TYPE_CHECKING:`` blocks are left out), so a circle hidden in a function-level
import is found as well as a top-level one.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import click
import grimp
import pytest

from dsqn_sdk.format.model import GENERATORS

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dsqn_sdk", "dsqn_backends", "dsqn_converters")
SOURCE_DIRS = ("dsqn_sdk", "backends", "converters", "examples")


@pytest.fixture(scope="module")
def graph():
    return grimp.build_graph(*PACKAGES, exclude_type_checking_imports=True)


def _cycles(graph) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), i.e. every import circle."""
    modules = sorted(graph.modules)
    edges = {m: sorted(i for i in graph.find_modules_directly_imported_by(m) if i in graph.modules) for m in modules}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for m in modules:
        if m not in index:
            visit(m)
    return found


def _is_package_init_cycle(component: list[str]) -> bool:
    """A package whose __init__ re-exports a submodule that imports a sibling through the package: the
    package name then appears in the component. Not a circle between concepts."""
    return any(any(other.startswith(m + ".") for other in component) for m in component)


def test_no_import_circle(graph):
    circles = [c for c in _cycles(graph) if not _is_package_init_cycle(c)]
    assert circles == []


def _imports_of(graph, package: str) -> set[str]:
    """Every module of the three packages that a module of ``package`` imports directly."""
    found = set()
    for module in graph.find_children(package) | graph.find_descendants(package) | {package}:
        found |= {i for i in graph.find_modules_directly_imported_by(module)
                  if i.split(".")[0] in PACKAGES and not (i == package or i.startswith(package + "."))}
    return found


def _under(module: str, prefixes: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


UPPER_FLOORS = ("dsqn_sdk.cli", "dsqn_sdk.json_reports", "dsqn_sdk.platform_table", "dsqn_sdk.experiments",
                "dsqn_sdk.tuning", "dsqn_sdk.finetune", "dsqn_sdk.runner", "dsqn_sdk.conformance")


def test_training_sits_below_the_runner_reports_bench_and_experiments(graph):
    assert {m for m in _imports_of(graph, "dsqn_sdk.training") if _under(m, UPPER_FLOORS)} == set()


CORE_API = ("dsqn_sdk.backend", "dsqn_sdk.format", "dsqn_sdk.encoding", "dsqn_sdk.decoding", "dsqn_sdk.spikes",
            "dsqn_sdk.energy", "dsqn_sdk.env_vars", "dsqn_sdk.neurons", "dsqn_sdk.units")


def test_backends_depend_only_on_the_core_api(graph):
    """A built-in backend imports what a third party's may: the core API, never the runner, CLI or training."""
    used = _imports_of(graph, "dsqn_backends")
    assert {m for m in used if m.startswith("dsqn_sdk") and not _under(m, CORE_API)} == set()
    assert {m for m in used if m.startswith("dsqn_converters")} == set()


def test_the_format_core_imports_nothing_else_of_the_sdk(graph):
    """Only the atomic-write utility, which imports nothing of the SDK itself."""
    assert _imports_of(graph, "dsqn_sdk.format") <= {"dsqn_sdk.atomic_write"}
    assert _imports_of(graph, "dsqn_sdk.atomic_write") == set()


def _source_files():
    for folder in SOURCE_DIRS:
        yield from (ROOT / folder).rglob("*.py")


def test_the_encodings_are_listed_once():
    """The generator names are written out together only where the format defines them; everything else
    takes :data:`GENERATORS` (or :data:`dsqn_sdk.encoding.RASTER_RULES`)."""
    home = ROOT / "dsqn_sdk" / "format" / "model.py"
    together = re.compile(r"[\"'](%s)[\"'][^\n]*[\"'](%s)[\"']" % ("|".join(GENERATORS), "|".join(GENERATORS)))
    offenders = [str(p.relative_to(ROOT)) for p in _source_files() if p != home and together.search(p.read_text())]
    assert offenders == []


def test_every_generator_has_its_raster_rule_and_every_choice_lists_them():
    from dsqn_sdk.cli.main import cli
    from dsqn_sdk.encoding import RASTER_RULES

    assert tuple(RASTER_RULES) == GENERATORS
    context = click.Context(cli)
    for name in ("convert", "import-nir", "train"):
        command = cli.get_command(context, name)
        option = next(p for p in command.params if p.name == "generator" and not p.hidden)
        assert isinstance(option.type, click.Choice) and tuple(option.type.choices) == GENERATORS, name


def _env_code_outside_tasks(tree: ast.AST) -> list[str]:
    """Calls of ``gym.make``/``gymnasium.make`` and tests of an env id by its name, in code (not docstrings)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            owner = node.func.value
            if node.func.attr == "make" and isinstance(owner, ast.Name) and owner.id in ("gym", "gymnasium"):
                found.append(f"line {node.lineno}: {owner.id}.make")
            if node.func.attr == "startswith" and "env_id" in ast.unparse(owner):
                found.append(f"line {node.lineno}: {ast.unparse(node)}")
        if isinstance(node, ast.Compare) and "env_id" in ast.unparse(node) and any(
                isinstance(c, ast.Constant) and isinstance(c.value, str) for c in node.comparators):
            found.append(f"line {node.lineno}: {ast.unparse(node)}")
    return found


def test_environments_are_made_in_one_place():
    """``gymnasium.make`` is called only by :mod:`dsqn_sdk.tasks`, and no code picks a behaviour by a task's name."""
    home = ROOT / "dsqn_sdk" / "tasks.py"
    offenders = {str(p.relative_to(ROOT)): found for p in _source_files() if p != home
                 and (found := _env_code_outside_tasks(ast.parse(p.read_text())))}
    assert offenders == {}


def test_a_new_task_is_one_entry(monkeypatch):
    """The worked example of CONTRIBUTING.md: one Task in dsqn_sdk.tasks.TASKS, and training, conversion
    labels and the encoding's scales follow."""
    from dsqn_sdk import tasks
    from dsqn_sdk.training.config import TrainConfig, resolve_config

    task = tasks.Task("MountainCar-v0", action_labels=("push_left", "no_push", "push_right"),
                      feature_scale=(1.2, 0.07), training=tasks.TrainingDefaults(hidden=(32, 32), T_sim=8))
    monkeypatch.setitem(tasks.TASKS, task.env_id, task)
    env = tasks.make_env("MountainCar-v0")
    try:
        cfg, net_cfg = resolve_config(TrainConfig(env_id="MountainCar-v0"), env)
    finally:
        env.close()
    assert cfg.layer_sizes == [4, 32, 32, 3] and cfg.T_sim == 8 and cfg.feature_scale == [1.2, 0.07]
    assert net_cfg.action_labels == ["push_left", "no_push", "push_right"]
