"""The installed package list in pyproject.toml must name every package folder on disk."""

from __future__ import annotations

from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_in_pyproject():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    folder_of = {name: folder for name, folder in config["package-dir"].items()}
    on_disk = set()
    for import_name, folder in folder_of.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            on_disk.add(".".join([import_name, *rel.parts]))
    assert on_disk == listed, f"add to / remove from pyproject packages: {sorted(on_disk ^ listed)}"


def test_no_generic_top_level_import_names_are_installed():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    top_level = {name.split(".")[0] for name in config["packages"]}
    assert top_level.isdisjoint({"backends", "converters", "tests", "spec", "utils"})
