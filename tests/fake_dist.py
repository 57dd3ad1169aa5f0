"""Register backends through real distribution metadata, without pip.

``make_dist`` writes ``<name>-<version>.dist-info/`` (METADATA and
entry_points.txt) and optional modules into a folder; put that folder on
``sys.path`` (PYTHONPATH of a subprocess) and ``importlib.metadata`` finds
the distribution exactly as it finds a pip-installed one.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def make_dist(site: Path, name: str, backends: dict[str, str], modules: dict[str, str] | None = None,
              version: str = "0.1.0") -> Path:
    site.mkdir(parents=True, exist_ok=True)
    info = site / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    lines = ["[dsqn_sdk.backends]"] + [f"{k} = {v}" for k, v in backends.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    for mod, src in (modules or {}).items():
        (site / f"{mod}.py").write_text(src)
    return site


def run_python(code: str, *paths: Path, env: dict[str, str] | None = None, args: list[str] | None = None):
    """Run ``code`` in a fresh interpreter with ``paths`` prepended to PYTHONPATH."""
    full_env = {**os.environ, **(env or {})}
    full_env["PYTHONPATH"] = os.pathsep.join([str(p) for p in paths] + [str(ROOT / "tests")]
                                             + ([full_env["PYTHONPATH"]] if full_env.get("PYTHONPATH") else []))
    return subprocess.run([sys.executable, "-c", code, *(args or [])], capture_output=True, text=True,
                          env=full_env, timeout=120)


QSNN_CLI = "import sys; from dsqn_sdk.cli.main import cli; sys.exit(cli())"
"""Code that runs the ``qsnn`` command with the subprocess's arguments."""
