"""Hostile inputs built at test time (nothing large is stored in the repository), and a runner that
measures a command's exit status, output, wall time and peak memory (its whole process tree)."""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

REPO = Path(__file__).resolve().parents[2]
VALID = REPO / "tests" / "fixtures" / "v1.0" / "valid" / "cartpole_scalar_threshold.qsnn"
HANG = REPO / "tests" / "fixtures" / "fuzz_found" / "hdf5_vlen_heap_hang.qsnn"
CHECKPOINT = REPO / "dsqn_sdk" / "models" / "cartpole.pt"
QSNN = str(Path(sys.executable).parent / "qsnn")
PEAK_RSS_LIMIT_MB = 500
"""The issue's memory target for every hostile input."""


@dataclass
class Outcome:
    rc: int
    stdout: str
    stderr: str
    wall_s: float
    peak_rss_mb: float

    @property
    def error_lines(self) -> list[str]:
        """The lines on stderr, indented progress lines aside; a traceback counts as many."""
        lines = [line for line in self.stderr.splitlines() if line.strip()]
        if any(line.startswith("Traceback") for line in lines):
            return lines
        return [line for line in lines if not line[0].isspace()]


_MEASURE = ("import resource, subprocess, sys, json\n"
            "p = subprocess.run(sys.argv[1:], capture_output=True, text=True, stdin=subprocess.DEVNULL)\n"
            "print(json.dumps({'rc': p.returncode, 'out': p.stdout, 'err': p.stderr,\n"
            "                  'rss_kb': resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss}))\n")


def run_measured(args: list[str], *, cwd: Path, timeout: float = 120, file_limit: int | None = None,
                 env: dict[str, str] | None = None) -> Outcome:
    """Run ``args`` in a fresh measuring process; peak RSS covers the command and its children."""
    def limit() -> None:
        if file_limit is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (file_limit, file_limit))

    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-P", "-c", _MEASURE, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, preexec_fn=limit, env=env)
    wall = time.perf_counter() - t0
    doc = json.loads(proc.stdout.strip().splitlines()[-1])
    return Outcome(doc["rc"], doc["out"], doc["err"], wall, doc["rss_kb"] / 1024)


def qsnn(*args: str, cwd: Path, **kw) -> Outcome:
    return run_measured([QSNN, *args], cwd=cwd, **kw)


def qsnn_inprocess(*args: str, cwd: Path) -> Outcome:
    """``qsnn ARGS`` through click's CliRunner in ``cwd`` (fast: for checks that end before any real work)."""
    from click.testing import CliRunner

    from dsqn_sdk.cli.main import cli

    old = os.getcwd()
    os.chdir(cwd)
    try:
        t0 = time.perf_counter()
        result = CliRunner().invoke(cli, list(args))
        wall = time.perf_counter() - t0
    finally:
        os.chdir(old)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return Outcome(result.exit_code, result.stdout, result.stderr, wall, float("nan"))


# ----------------------------------------------------------------------------- .qsnn bombs
def copy_valid(folder: Path, name: str = "m.qsnn") -> Path:
    target = folder / name
    shutil.copy(VALID, target)
    return target


def gzip_bomb(folder: Path) -> Path:
    """An optional dataset that inflates to 128 MiB (float64 4096 x 4096) from a few hundred bytes on disk:
    declared with a fill value and gzip, never written, so HDF5 would build every byte on read."""
    path = copy_valid(folder, "gzip_bomb.qsnn")
    with h5py.File(path, "a") as f:
        f.create_dataset("vendor/bomb", shape=(4096, 4096), dtype=np.float64, chunks=(1024, 1024),
                         compression="gzip", fillvalue=1.5)
    return path


def many_chunks(folder: Path) -> Path:
    """10^6 chunks of one byte each (shape 10^6, chunk 1)."""
    path = copy_valid(folder, "many_chunks.qsnn")
    with h5py.File(path, "a") as f:
        f.create_dataset("vendor/confetti", shape=(1_000_000,), dtype=np.int8, chunks=(1,), fillvalue=1)
    return path


def huge_chunk(folder: Path) -> Path:
    """A 1-element dataset whose single chunk is declared 2^24 float64 elements (128 MiB inflated to read it)."""
    path = copy_valid(folder, "huge_chunk.qsnn")
    with h5py.File(path, "a") as f:
        f.create_dataset("vendor/tiny", shape=(1,), maxshape=(None,), dtype=np.float64, chunks=(1 << 24,))
    return path


def many_datasets_at_cap(folder: Path, n: int = 300) -> Path:
    """``n`` optional float64 datasets of 512 KiB each (fill only, gzip): 157 MiB if read, a few KB on disk."""
    path = copy_valid(folder, "many_datasets.qsnn")
    with h5py.File(path, "a") as f:
        g = f.create_group("vendor")
        for i in range(n):
            g.create_dataset(f"d{i}", shape=(256, 256), dtype=np.float64, chunks=(256, 256), fillvalue=1.0,
                             compression="gzip")
    return path


def many_attributes(folder: Path, n_groups: int = 20, per_group: int = 250) -> Path:
    """5,000 small attributes spread over 20 groups (each group under the per-object cap)."""
    path = copy_valid(folder, "many_attrs.qsnn")
    with h5py.File(path, "a") as f:
        for g in range(n_groups):
            grp = f.create_group(f"vendor{g}")
            for a in range(per_group):
                grp.attrs[f"a{a}"] = a
    return path


def json_records_bomb(folder: Path, records: int = 200_000) -> Path:
    """``/provenance@tuning_json`` holding ``records`` records (megabytes of JSON, gigabytes once parsed)."""
    path = copy_valid(folder, "json_records.qsnn")
    text = "[" + ",".join(['{"parameter":"x","values":[1],"results":[1]}'] * records) + "]"
    with h5py.File(path, "a") as f:
        f.require_group("provenance").attrs["tuning_json"] = text
    return path


def deep_json(folder: Path, depth: int = 100_000) -> Path:
    path = copy_valid(folder, "deep_json.qsnn")
    with h5py.File(path, "a") as f:
        f.require_group("provenance").attrs["tuning_json"] = "[" * depth + "]" * depth
    return path


def long_string(folder: Path, size: int = 8 * 1024 * 1024) -> Path:
    """An optional string attribute of ``size`` bytes (variable-length: no size in the metadata)."""
    path = copy_valid(folder, "long_string.qsnn")
    with h5py.File(path, "a") as f:
        f["timing"].attrs["note"] = "x" * size
    return path


def escape_name(folder: Path) -> Path:
    """A valid model whose name carries terminal escape sequences."""
    from dsqn_sdk.format import read_qsnn, write_qsnn

    model = read_qsnn(VALID)
    model.metadata.root.model_name = "evil\x1b[2J\x1b]0;pwned\x07name\nsecond line"
    return write_qsnn(model, folder / "escape.qsnn")


QSNN_BOMBS = {
    "gzip_bomb": (gzip_bomb, "QSNN-E027"),
    "many_chunks": (many_chunks, "QSNN-E028"),
    "huge_chunk": (huge_chunk, "QSNN-E028"),
    "many_datasets": (many_datasets_at_cap, "QSNN-E027"),
    "many_attributes": (many_attributes, "QSNN-E029"),
    "json_records": (json_records_bomb, "QSNN-E030"),
    "deep_json": (deep_json, "QSNN-E030"),
    "long_string": (long_string, "QSNN-E030"),
}
"""name -> (builder, the error code the reader must give)"""


def plant_modules(folder: Path, names=("json", "pickle", "numpy")) -> Path:
    """Put ``<name>.py`` files in ``folder`` that leave a marker file when imported; return the marker folder."""
    marks = folder / "imported"
    marks.mkdir()
    for name in names:
        (folder / f"{name}.py").write_text(
            f"import os\nopen(os.path.join({str(marks)!r}, {name!r}), 'w').close()\n"
            f"raise ImportError('planted {name} module ran')\n")
    return marks


def partial_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if p.name.endswith((".partial", ".tmp")))


def sha(path: Path) -> str:
    import hashlib
    return hashlib.sha256(path.read_bytes()).hexdigest()


def env_without_safe_path() -> dict[str, str]:
    """This environment minus PYTHONSAFEPATH, so a test sees what qsnn itself does."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONSAFEPATH"}
