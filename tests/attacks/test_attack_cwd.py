"""No code from the working directory: json.py, pickle.py and numpy.py planted in the cwd never run.

Every child Python that qsnn starts (the isolated reader behind check/inspect/run/tune/export-nir,
the --seeds worker processes) must start with a safe import path.
"""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
from hostile import CHECKPOINT, VALID, env_without_safe_path, plant_modules, qsnn


@pytest.fixture
def planted(tmp_path):
    shutil.copy(VALID, tmp_path / "m.qsnn")
    shutil.copy(CHECKPOINT, tmp_path / "c.pt")
    marks = plant_modules(tmp_path)
    return tmp_path, marks


COMMANDS = {
    "check": ["check", "m.qsnn"],
    "inspect": ["inspect", "m.qsnn"],
    "run": ["run", "m.qsnn", "--episodes", "1"],
    "tune": ["tune", "m.qsnn", "-o", "t.qsnn", "--episodes", "1", "--scales", "1.0"],
    "convert": ["convert", "c.pt", "-o", "c.qsnn", "--check-observations", "0"],
    "export-nir": ["export-nir", "m.qsnn", "-o", "m.nir"],
    "train --seeds": ["train", "--env", "CartPole-v1", "-o", "s.pt", "--seeds", "0,1", "--jobs", "2",
                      "--max-episodes", "1", "--eval-every", "1", "--eval-episodes", "1", "--quiet"],
}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_no_command_imports_from_the_working_directory(planted, name):
    folder, marks = planted
    out = qsnn(*COMMANDS[name], cwd=folder, env=env_without_safe_path(), timeout=300)
    assert out.rc == 0, out.stderr[-2000:]
    assert sorted(p.name for p in marks.iterdir()) == []


def test_import_nir_imports_nothing_from_the_working_directory(planted):
    folder, marks = planted
    assert qsnn("export-nir", "m.qsnn", "-o", "m.nir", cwd=folder, env=env_without_safe_path()).rc == 0
    out = qsnn("import-nir", "m.nir", "-o", "back.qsnn", cwd=folder, env=env_without_safe_path())
    assert out.rc == 0, out.stderr
    assert sorted(p.name for p in marks.iterdir()) == []


def test_library_isolated_check_child_imports_nothing_from_the_working_directory(planted):
    """check_file(path, timeout_s=...) from a notebook or script started in that folder."""
    folder, marks = planted
    code = ("from dsqn_sdk.format import check_file, read_qsnn_isolated\n"
            "assert check_file('m.qsnn', timeout_s=60) == []\n"
            "read_qsnn_isolated('m.qsnn')\n")
    proc = subprocess.run([sys.executable, "-P", "-c", code], cwd=folder, capture_output=True, text=True,
                          timeout=120, env=env_without_safe_path())
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in marks.iterdir()) == []


def test_the_planted_modules_would_run_without_the_safe_path(planted):
    """The probe itself works: a plain ``python -c`` in that folder does import the planted json.py."""
    folder, marks = planted
    subprocess.run([sys.executable, "-c", "import json"], cwd=folder, capture_output=True,
                   env=env_without_safe_path(), timeout=60)
    assert "json" in [p.name for p in marks.iterdir()]
