"""Hostile and malformed NIR files: each is one line with a code, in bounded time, reads nothing
outside the file and writes nothing (qsnn import-nir and dsqn_converters.nir_reading)."""

from __future__ import annotations

import json
import os
import time

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from convert_helpers import exact_float_network, output_args

from dsqn_converters import quantize_network
from dsqn_converters.nir_export import export_nir, write_nir_atomic
from dsqn_converters.nir_import import import_nir
from dsqn_converters.nir_reading import NIR_ERROR_CODES, NIRReadError, nir_error, read_nir_file
from dsqn_sdk.cli.main import cli
from dsqn_sdk.format.errors import ERROR_CODES

nir = pytest.importorskip("nir")

BOUND_S = 20.0
"""a hostile file must be refused well within the reader's 30 s child-process limit"""


def _model(**kw):
    fnet = exact_float_network(reset="zero", reset_delay=False, **kw)
    return quantize_network(fnet, lam=1, rounding="nearest")[0]


@pytest.fixture
def nir_file(tmp_path):
    path = tmp_path / "model.nir"
    graph, _ = export_nir(_model())
    write_nir_atomic(graph, str(path))
    return path


def _import_cli(src, out, *extra):
    """Run qsnn import-nir; (exit code, output, seconds)."""
    t0 = time.monotonic()
    r = CliRunner().invoke(cli, ["import-nir", str(src), *output_args("import-nir", out), *extra])
    return r.exit_code, r.output, time.monotonic() - t0


def _assert_refused(src, tmp_path, code, *extra):
    """One line naming ``code``, exit 1, bounded time, the existing output untouched, nothing new written."""
    out = tmp_path / "out.qsnn"
    out.write_bytes(b"previous contents")
    before = sorted(p.name for p in tmp_path.iterdir())
    rc, output, seconds = _import_cli(src, out, *extra)
    assert rc == 1, output
    lines = output.strip().splitlines()
    assert len(lines) == 1 and code in lines[0] and "Traceback" not in output, output
    assert seconds < BOUND_S
    assert out.read_bytes() == b"previous contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    return lines[0]


def _replace(path, where, make):
    with h5py.File(path, "a") as f:
        del f[where]
        make(f)


# ----------------------------------------------------------------------------- container attacks
def test_external_link_to_another_hdf5_file_is_refused(nir_file, tmp_path):
    other = tmp_path / "secret.h5"
    with h5py.File(other, "w") as f:
        f["w"] = np.full((16, 8), 7.0, np.float32)
    _replace(nir_file, "node/nodes/fc0/weight",
             lambda f: f.__setitem__("node/nodes/fc0/weight", h5py.ExternalLink(str(other), "/w")))
    line = _assert_refused(nir_file, tmp_path, "QSNN-E005")
    assert "/node/nodes/fc0/weight" in line


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_external_link_to_a_fifo_is_refused_without_opening_it(nir_file, tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    _replace(nir_file, "node/nodes/fc0",
             lambda f: f.__setitem__("node/nodes/fc0", h5py.ExternalLink(str(fifo), "/")))
    # opening the FIFO would block until a writer comes: refusing in bounded time shows it was not opened
    _assert_refused(nir_file, tmp_path, "QSNN-E005")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_given_as_the_nir_file_is_refused(tmp_path):
    fifo = tmp_path / "pipe.nir"
    os.mkfifo(fifo)
    _assert_refused(fifo, tmp_path, "QSNN-E001")


def test_external_raw_storage_is_refused(nir_file, tmp_path):
    raw = tmp_path / "raw.bin"
    raw.write_bytes(np.full(16 * 8, 3.0, np.float32).tobytes())
    _replace(nir_file, "node/nodes/fc0/weight",
             lambda f: f.create_dataset("node/nodes/fc0/weight", shape=(16, 8), dtype=np.float32,
                                        external=[(str(raw), 0, raw.stat().st_size)]))
    _assert_refused(nir_file, tmp_path, "QSNN-E007")


def test_a_link_cycle_is_refused(nir_file, tmp_path):
    with h5py.File(nir_file, "a") as f:
        f["node/nodes/fc0/loop"] = f["node/nodes/fc0"]  # hard link to its own parent group
    _assert_refused(nir_file, tmp_path, "QSNN-E006")


def test_a_soft_link_is_refused(nir_file, tmp_path):
    _replace(nir_file, "node/nodes/fc1/weight",
             lambda f: f.__setitem__("node/nodes/fc1/weight", h5py.SoftLink("/node/nodes/fc0/weight")))
    _assert_refused(nir_file, tmp_path, "QSNN-E006")


def test_an_oversized_dataset_is_refused_before_it_is_read(nir_file, tmp_path):
    # 4100 x 4100 float64 zeros = 134 MB in memory, a few hundred kB on disk (gzip)
    _replace(nir_file, "node/nodes/fc0/weight",
             lambda f: f.create_dataset("node/nodes/fc0/weight", shape=(4100, 4100), dtype=np.float64,
                                        chunks=(1024, 1024), compression="gzip", fillvalue=0.0))
    assert nir_file.stat().st_size < 5_000_000
    _assert_refused(nir_file, tmp_path, "QSNN-E011")


def test_a_filter_outside_the_whitelist_is_refused(nir_file, tmp_path):
    w = np.ones((16, 8), np.float32)
    _replace(nir_file, "node/nodes/fc0/weight",
             lambda f: f.create_dataset("node/nodes/fc0/weight", data=w, compression="lzf"))
    _assert_refused(nir_file, tmp_path, "QSNN-E010")


def test_a_file_that_is_not_hdf5_is_refused(tmp_path):
    src = tmp_path / "x.nir"
    src.write_bytes(b"\x00" * 64)
    _assert_refused(src, tmp_path, "QSNN-E002")


# ----------------------------------------------------------------------------- tampered metadata['qsnn']
def _tamper_record(path, change):
    with h5py.File(path, "a") as f:
        rec = json.loads(f["node/metadata/qsnn/json"][()].decode())
        change(rec)
        del f["node/metadata/qsnn/json"]
        f.create_dataset("node/metadata/qsnn/json", data=json.dumps(rec), dtype=h5py.string_dtype())


@pytest.mark.parametrize("change, code, where", [
    (lambda r: r["qsnn_metadata"]["timing"].__setitem__("T_sim", "ten"), "QSNN-E013", "timing.T_sim"),
    (lambda r: r["qsnn_metadata"].pop("task"), "QSNN-E012", "task"),
    (lambda r: r.__setitem__("layers", 5), "QSNN-E013", "layers"),
    (lambda r: r["layers"][0].__setitem__("reset", "explode"), "QSNN-E013", "layers.0.reset"),
    (lambda r: r["qsnn_metadata"]["timing"].__setitem__("T_sim", 0), "QSNN-E018", "T_sim"),
    (lambda r: r["layers"].pop(), "QSNN-E026", "layers"),
    (lambda r: r.__setitem__("version", 99), "NIR-E107", "v99"),
])
def test_a_tampered_metadata_record_gives_the_qsnn_error(nir_file, tmp_path, change, code, where):
    _tamper_record(nir_file, change)
    line = _assert_refused(nir_file, tmp_path, code)
    assert where in line


def test_metadata_json_that_is_not_json_is_refused(nir_file, tmp_path):
    with h5py.File(nir_file, "a") as f:
        del f["node/metadata/qsnn/json"]
        f.create_dataset("node/metadata/qsnn/json", data="{not json", dtype=h5py.string_dtype())
    _assert_refused(nir_file, tmp_path, "NIR-E107")


# ----------------------------------------------------------------------------- bad graphs
def _write_graph(path, nodes, edges):
    nir.write(str(path), nir.NIRGraph(nodes=nodes, edges=edges, type_check=False))


def _chain(w1=(4, 8), w2=(2, 4)):
    lif = nir.LIF(tau=np.full(w1[0], 5e-4), r=np.full(w1[0], 5.0), v_leak=np.zeros(w1[0]),
                  v_threshold=np.ones(w1[0]), v_reset=np.zeros(w1[0]))
    li = nir.LI(tau=np.full(w2[0], 5e-4), r=np.full(w2[0], 5.0), v_leak=np.zeros(w2[0]))
    return {"input": nir.Input(input_type={"input": np.array([8])}), "fc": nir.Linear(weight=np.ones(w1, np.float32)),
            "lif": lif, "fc2": nir.Linear(weight=np.ones(w2, np.float32)), "li": li,
            "output": nir.Output(output_type={"output": np.array([2])})}


_OPTS = ("--T", "5", "--env", "CartPole-v0")
_EDGES = [("input", "fc"), ("fc", "lif"), ("lif", "fc2"), ("fc2", "li"), ("li", "output")]


def test_unsupported_node_type_is_named(tmp_path):
    nodes = _chain()
    nodes["lif"] = nir.Threshold(threshold=np.ones(4))
    _write_graph(tmp_path / "g.nir", nodes, _EDGES)
    line = _assert_refused(tmp_path / "g.nir", tmp_path, "NIR-E103", *_OPTS)
    assert "Threshold" in line and "node lif" in line


def test_recurrent_edge_is_refused(tmp_path):
    _write_graph(tmp_path / "g.nir", _chain(w1=(4, 8)) | {"rec": nir.Linear(weight=np.ones((4, 4), np.float32))},
                 _EDGES + [("lif", "rec"), ("rec", "lif")])
    _assert_refused(tmp_path / "g.nir", tmp_path, "NIR-E104", *_OPTS)


@pytest.mark.parametrize("nodes_change, what", [
    (lambda n: n.__setitem__("fc2", nir.Linear(weight=np.ones((2, 5), np.float32))), "inputs"),
    (lambda n: n.__setitem__("li", nir.LI(tau=np.full(3, 5e-4), r=np.full(3, 5.0), v_leak=np.zeros(3))), "tau"),
    (lambda n: n.__setitem__("output", nir.Output(output_type={"output": np.array([3])})), "Output"),
])
def test_mismatched_shapes_are_refused(tmp_path, nodes_change, what):
    nodes = _chain()
    nodes_change(nodes)
    _write_graph(tmp_path / "g.nir", nodes, _EDGES)
    line = _assert_refused(tmp_path / "g.nir", tmp_path, "NIR-E105", *_OPTS)
    assert what in line


def test_missing_discrete_time_settings_are_a_coded_error(tmp_path):
    _write_graph(tmp_path / "g.nir", _chain(), _EDGES)
    line = _assert_refused(tmp_path / "g.nir", tmp_path, "NIR-E108")
    assert "T_sim" in line


def test_infinite_tau_names_the_node_and_the_cause(tmp_path):
    nodes = _chain()
    nodes["li"] = nir.LI(tau=np.full(2, np.inf), r=np.full(2, np.inf), v_leak=np.zeros(2))
    _write_graph(tmp_path / "g.nir", nodes, _EDGES)
    line = _assert_refused(tmp_path / "g.nir", tmp_path, "NIR-E106", *_OPTS)
    assert "node li" in line and "infinite tau or r" in line and "weight" not in line


def test_graph_codes_are_their_own_family_and_undocumented_ones_are_refused():
    assert set(NIR_ERROR_CODES).isdisjoint(ERROR_CODES)
    with pytest.raises(ValueError, match="undocumented"):
        nir_error("NIR-E999", "x")


def test_in_process_reading_applies_the_same_scan(nir_file, tmp_path):
    raw = tmp_path / "raw.bin"
    raw.write_bytes(bytes(16 * 8 * 4))
    _replace(nir_file, "node/nodes/fc0/weight",
             lambda f: f.create_dataset("node/nodes/fc0/weight", shape=(16, 8), dtype=np.float32,
                                        external=[(str(raw), 0, raw.stat().st_size)]))
    with pytest.raises(NIRReadError) as exc:
        read_nir_file(nir_file, timeout_s=None)
    assert exc.value.code == "QSNN-E007" and str(nir_file) in str(exc.value)


def test_a_hanging_reader_is_stopped_by_the_time_limit(nir_file, monkeypatch):
    import dsqn_converters.nir_reading as reading

    monkeypatch.setattr(reading, "_child_command", lambda path: ["/bin/sleep", "30"])
    t0 = time.monotonic()
    with pytest.raises(NIRReadError) as exc:
        read_nir_file(nir_file, timeout_s=1.0)
    assert exc.value.code == "QSNN-E002" and "within 1 s" in str(exc.value)
    assert time.monotonic() - t0 < 10


def test_files_of_other_libraries_that_fail_nirs_type_check_are_read(tmp_path):
    """A [[1 8]]-shaped Input, as sinabs and rockpool write, fails nir.read's type check; shapes are checked here."""
    nodes = _chain(w1=(4, 8))
    nodes["input"] = nir.Input(input_type={"input": np.array([1, 8])})
    _write_graph(tmp_path / "g.nir", nodes, _EDGES)
    graph = read_nir_file(tmp_path / "g.nir")
    model, _ = import_nir(graph, T_sim=5, env_id="CartPole-v0")
    assert model.layers[0].weight.shape == (4, 8)
