"""Importing the format core (and the format CLI) pulls in no torch, gymnasium or backend."""

from __future__ import annotations

import json
import subprocess
import sys

FORBIDDEN = ("torch", "gymnasium", "snntorch", "numba", "dsqn_backends", "dsqn_converters", "spinnaker2")


def _loaded_after(code: str) -> list[str]:
    probe = (f"{code}\nimport sys, json\n"
             f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r})))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_format_core_imports_nothing_heavy():
    assert _loaded_after("import dsqn_sdk.format, dsqn_sdk.format.check, dsqn_sdk.format.schema, "
                         "dsqn_sdk.format.summary, dsqn_sdk.format.build") == []


def test_probe_would_see_a_heavy_import():
    assert "gymnasium" in _loaded_after("import gymnasium")


def test_format_cli_imports_nothing_heavy():
    assert _loaded_after("import dsqn_sdk.cli.format_cmds") == []


def test_neurons_import_nothing_heavy():
    """dsqn_sdk.neurons, the one home of the neuron dynamics, needs only NumPy and the format core."""
    assert _loaded_after("import dsqn_sdk.neurons, dsqn_sdk.neurons.lif") == []
