"""Writes that never lose or clobber: full disks, kill -9, outputs that are inputs, long names, in-place rewrites."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time

import h5py
import numpy as np
import pytest
from hostile import CHECKPOINT, QSNN, REPO, VALID, partial_files, qsnn, qsnn_inprocess, sha

from dsqn_sdk.atomic_write import remove_stale_temps, write_bytes_atomic
from dsqn_sdk.format import QSNNFormatError, read_qsnn, write_qsnn

UNKNOWN = REPO / "tests" / "fixtures" / "v1.0" / "valid" / "cartpole_minor_1_7_unknown_items.qsnn"
OLD = b"the previous output, which must survive\n"
TRAIN = ["train", "--env", "CartPole-v1", "--max-episodes", "2", "--eval-every", "1", "--eval-episodes", "1",
         "--quiet"]


@pytest.fixture
def work(tmp_path):
    shutil.copy(VALID, tmp_path / "m.qsnn")
    shutil.copy(CHECKPOINT, tmp_path / "c.pt")
    return tmp_path


def _commands(target: str) -> dict[str, list[str]]:
    return {
        "convert": ["convert", "c.pt", "-o", target, "--check-observations", "0"],
        "convert --plot": ["convert", "c.pt", "-o", "c.qsnn", "--check-observations", "0", "--plot", "plots"],
        "train": [*TRAIN, "-o", target],
        "tune": ["tune", "m.qsnn", "-o", target, "--episodes", "1", "--scales", "1.0"],
        "run --record": ["run", "m.qsnn", "--episodes", "2", "--record", target],
        "export-nir": ["export-nir", "m.qsnn", "-o", target],
    }


def _all_items(path) -> set[str]:
    out: set[str] = set()
    with h5py.File(path, "r") as f:
        out.update(f"/@{a}" for a in f.attrs)

        def visit(name, obj):
            out.add(f"/{name}")
            out.update(f"/{name}@{a}" for a in obj.attrs)
        f.visititems(visit)
    return out


# ----------------------------------------------------------------------------- full disk
@pytest.mark.parametrize("name", sorted(_commands("out")))
def test_full_disk_is_one_line_and_the_old_output_survives(work, name):
    target = "plots/weights_layer0_fcs.0.png" if name == "convert --plot" else "out"
    (work / "plots").mkdir()
    (work / target).write_bytes(OLD)
    out = qsnn(*_commands("out")[name], cwd=work, file_limit=4096, timeout=300)  # ulimit -f: 4 KiB per file
    assert out.rc == 1, out.stdout + out.stderr
    assert len(out.error_lines) == 1 and "File too large" in out.error_lines[0], out.stderr[-3000:]
    assert (work / target).read_bytes() == OLD
    assert partial_files(work) == []


# ----------------------------------------------------------------------------- outputs that are inputs
@pytest.mark.parametrize("args,victim", [
    (["convert", "c.pt", "-o", "c.pt"], "c.pt"),
    (["convert", "c.pt", "-o", "./sub/../c.pt"], "c.pt"),
    (["run", "m.qsnn", "--record", "m.qsnn", "--episodes", "1"], "m.qsnn"),
    (["export-nir", "m.qsnn", "-o", "m.qsnn"], "m.qsnn"),
    ([*TRAIN, "-o", "best.json", "--safetensors"], None),
    ([*TRAIN, "-o", "c.pt", "--init-from", "c.pt"], "c.pt"),
])
def test_an_output_that_is_an_input_is_refused(work, args, victim):
    (work / "sub").mkdir()
    before = {p.name: sha(p) for p in work.iterdir() if p.is_file()}
    out = qsnn_inprocess(*args, cwd=work)
    assert out.rc in (1, 2) and len(out.error_lines) == 1, out.stderr
    assert "same file" in out.error_lines[0]
    assert {p.name: sha(p) for p in work.iterdir() if p.is_file()} == before
    if victim:
        assert victim in out.error_lines[0]


def test_tune_in_place_keeps_every_unknown_item_and_writes_a_readable_file(tmp_path):
    path = tmp_path / "m.qsnn"
    shutil.copy(UNKNOWN, path)
    with h5py.File(path, "a") as f:  # more unknown items, compressed, at every level the spec allows
        f.create_dataset("vendor/packed", data=np.arange(5000, dtype=np.float32), compression="gzip", chunks=(500,))
        f["vendor"].attrs["unit"] = "mV"
        f["network/layers/0"].attrs["vendor_note"] = "kept"
        f["network/layers/0/weight"].attrs["unit"] = "lsb"
        f.create_group("network/layers/0/calibration").create_dataset("g", data=np.ones(3))
    before = _all_items(path)
    out = qsnn("tune", str(path), "-o", str(path), "--episodes", "1", "--scales", "1.0", cwd=tmp_path)
    assert out.rc == 0, out.stderr
    read_qsnn(path)
    assert before - _all_items(path) == set()


def test_a_writer_never_writes_a_file_its_reader_refuses(tmp_path):
    path = tmp_path / "m.qsnn"
    path.write_bytes(OLD)
    model = read_qsnn(VALID)
    model.extras["/timing@note"] = "x" * (100 * 1024)  # over the string cap: the reader would refuse it
    with pytest.raises(QSNNFormatError) as info:
        write_qsnn(model, path)
    assert "QSNN-E030" in str(info.value) and "nothing written" in str(info.value)
    assert path.read_bytes() == OLD and partial_files(tmp_path) == []


def test_a_name_up_to_the_file_system_limit_works(work):
    name = "m" * 245 + ".qsnn"  # 250 characters
    out = qsnn("convert", "c.pt", "-o", name, "--check-observations", "0", cwd=work)
    assert out.rc == 0, out.stderr
    assert read_qsnn(work / name).layer_sizes
    assert qsnn("export-nir", name, "-o", "n" * 246 + ".nir", cwd=work).rc == 0


# ----------------------------------------------------------------------------- kill -9
def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


@pytest.mark.parametrize("name,delay", [("convert", 1.5), ("train", 6.0), ("tune", 2.0), ("run --record", 2.0),
                                        ("export-nir", 1.0)])
def test_kill_9_loses_nothing_and_the_next_run_leaves_no_temp_file(work, name, delay):
    target = work / "out"
    target.write_bytes(OLD)
    # what a writer killed inside its final write leaves: a temp file named after a process that is gone
    stale = work / f".out.{_dead_pid()}.0123abcd.partial"
    stale.write_bytes(b"half a file")
    args = _commands("out")[name]
    proc = subprocess.Popen([QSNN, *args], cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    data = target.read_bytes()
    assert data == OLD or len(data) > len(OLD)  # the old file or a complete new one (checked below)
    again = subprocess.run([QSNN, *args], cwd=work, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert partial_files(work) == []  # the stale temp file was removed by the next write
    if name in ("convert", "tune"):
        read_qsnn(target)


def test_stale_temp_files_of_live_writers_are_left_alone(tmp_path):
    live = tmp_path / f".out.{os.getpid()}.0123abcd.partial"
    dead = tmp_path / f".out.{_dead_pid()}.89abcdef.partial"
    other = tmp_path / f".other.{_dead_pid()}.89abcdef.partial"
    for p in (live, dead, other):
        p.write_bytes(b"x")
    write_bytes_atomic(tmp_path / "out", b"new")
    assert live.exists() and not dead.exists() and other.exists()
    assert remove_stale_temps(tmp_path / "other") == [other]
