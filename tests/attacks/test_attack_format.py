"""Resource bombs in .qsnn files: every reader path refuses them with a code, in bounded time and memory.

Each bomb was accepted (or cost gigabytes / hung) before the byte, chunk, attribute and JSON budgets
of the safe-reading profile and the isolated reader existed.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from hostile import HANG, PEAK_RSS_LIMIT_MB, QSNN_BOMBS, copy_valid, escape_name, long_string, partial_files, qsnn

from dsqn_sdk.format import QSNNFormatError, read_qsnn
from dsqn_sdk.format import io as qio
from dsqn_sdk.format.isolation import run_isolated_read


def _codes(path) -> list[str]:
    with pytest.raises(QSNNFormatError) as info:
        read_qsnn(path)
    return [i.code for i in info.value.issues]


@pytest.mark.parametrize("name", sorted(QSNN_BOMBS))
def test_library_reader_refuses_each_bomb_before_reading_it(tmp_path, name):
    build, code = QSNN_BOMBS[name]
    path = build(tmp_path)
    assert code in _codes(path)


@pytest.mark.parametrize("name", sorted(QSNN_BOMBS))
def test_qsnn_check_refuses_each_bomb_in_bounded_memory(tmp_path, name):
    build, code = QSNN_BOMBS[name]
    path = build(tmp_path)
    out = qsnn("check", str(path), cwd=tmp_path)
    assert out.rc == 1, out.stderr
    assert f"{code} at " in out.stdout and "Traceback" not in out.stdout + out.stderr
    assert out.peak_rss_mb < PEAK_RSS_LIMIT_MB


@pytest.mark.parametrize("command,bomb", [
    ("inspect", "gzip_bomb"), ("inspect", "hang"),
    ("run", "many_datasets"), ("run", "hang"),
    ("export-nir", "json_records"), ("export-nir", "hang"),
    ("tune", "many_chunks"),
])
def test_every_command_that_opens_a_model_refuses_bombs_with_one_line(tmp_path, command, bomb):
    if bomb == "hang":
        path, code = tmp_path / "hang.qsnn", "QSNN-E031"
        path.write_bytes(HANG.read_bytes())
    else:
        build, code = QSNN_BOMBS[bomb]
        path = build(tmp_path)
    extra = {"inspect": [], "run": ["--episodes", "1"], "export-nir": ["-o", str(tmp_path / "out.nir")],
             "tune": ["-o", str(tmp_path / "out.qsnn"), "--episodes", "1"]}[command]
    out = qsnn(command, str(path), *extra, cwd=tmp_path, timeout=60)
    assert out.rc == 1, out.stdout + out.stderr
    assert len(out.error_lines) == 1 and code in out.error_lines[0], out.stderr
    assert out.peak_rss_mb < PEAK_RSS_LIMIT_MB
    assert out.wall_s < 30  # the hang is cut by the reader's 3 s CPU budget; before, these ran > 90 s
    assert not (tmp_path / "out.nir").exists() and not (tmp_path / "out.qsnn").exists()
    assert partial_files(tmp_path) == []


def test_isolated_reader_memory_budget_stops_an_unbounded_read(tmp_path):
    """A variable-length string has no size in the metadata; only the child's memory limit bounds it."""
    path = long_string(tmp_path, size=12 * 1024 * 1024)
    model, issues = run_isolated_read(path, memory_bytes=4 * 1024 * 1024)
    assert model is None and [i.code for i in issues] == ["QSNN-E031"]
    assert "memory" in issues[0].message


def test_isolated_reader_returns_the_same_model_as_in_process(tmp_path):
    from dsqn_sdk.format import read_qsnn_isolated

    path = copy_valid(tmp_path)
    with h5py.File(path, "a") as f:  # unknown items of every kind the reader keeps
        f.attrs["empty"] = h5py.Empty("f4")
        f["timing"].attrs["raw"] = b"bytes"
        f["timing"].attrs["names"] = np.array(["a", "b"], dtype=h5py.string_dtype())
        f.create_dataset("vendor/flag", data=np.array([True, False]))
    a, b = read_qsnn(path), read_qsnn_isolated(path)
    assert a.layer_sizes == b.layer_sizes and a.metadata == b.metadata
    assert sorted(a.extras) == sorted(b.extras) and isinstance(b.extras["/@empty"], h5py.Empty)
    assert all(np.array_equal(x.weight, y.weight) for x, y in zip(a.layers, b.layers))


def test_many_attributes_at_the_byte_cap_are_refused(tmp_path):
    """130 attributes of 512 KiB each (each under its own caps) exceed the 64 MiB total."""
    path = copy_valid(tmp_path)
    with h5py.File(path, "a", libver="latest") as f:  # dense attribute storage: attributes over 64 KiB
        for g in range(2):
            grp = f.create_group(f"vendor{g}")
            for a in range(65):
                grp.attrs[f"a{a}"] = np.zeros(65_536, np.float64)
    assert "QSNN-E027" in _codes(path)


def test_an_unknown_item_within_the_caps_is_still_accepted(tmp_path):
    path = copy_valid(tmp_path)
    with h5py.File(path, "a") as f:
        f.create_dataset("vendor/calibration", data=np.arange(1000, dtype=np.float32), compression="gzip",
                         chunks=(100,))
        f["vendor"].attrs["note"] = "within the caps"
    model = read_qsnn(path)
    assert "/vendor/calibration" in model.extras


def test_inspect_escapes_control_characters_from_the_file(tmp_path):
    path = escape_name(tmp_path)
    out = qsnn("inspect", str(path), cwd=tmp_path)
    assert out.rc == 0, out.stderr
    assert "\x1b" not in out.stdout and "\x07" not in out.stdout
    assert "\\x1b[2J" in out.stdout and "\\nsecond line" in out.stdout


def test_a_bug_in_the_reader_is_reported_as_a_bug_not_as_a_corrupt_file(tmp_path, monkeypatch):
    path = copy_valid(tmp_path)

    def broken(names):
        raise AttributeError("'NoneType' object has no attribute 'split'")

    monkeypatch.setattr(qio, "_layer_order", broken)
    with pytest.raises(QSNNFormatError) as info:
        read_qsnn(path)
    assert info.value.issues[0].message.startswith(qio.INTERNAL_ERROR_PREFIX)


def test_a_string_that_is_not_utf8_is_refused_not_accepted_unwritable():
    """Found by scripts/fuzz_format.py (seed 2027, case 9097): the model used to load, then fail to write."""
    from hostile import REPO

    path = REPO / "tests" / "fixtures" / "fuzz_found" / "non_utf8_string.qsnn"
    with pytest.raises(QSNNFormatError) as info:
        read_qsnn(path)
    assert info.value.issues[0].code == "QSNN-E013" and "UTF-8" in info.value.issues[0].message
