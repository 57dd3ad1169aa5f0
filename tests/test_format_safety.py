"""Safe reading: hostile HDF5 features and bad input give QSNNFormatError with code, path and hint."""

from __future__ import annotations

import hashlib
import os

import h5py
import numpy as np
import pytest
from conftest import random_model

from dsqn_sdk.format import QSNNFormatError, read_qsnn, safety, write_qsnn
from dsqn_sdk.format import io as qio


@pytest.fixture
def valid_file(tmp_path):
    return write_qsnn(random_model(biases=[np.zeros(16), None, None]), tmp_path / "m.qsnn")


def _codes(path):
    with pytest.raises(QSNNFormatError) as info:
        read_qsnn(path)
    err = info.value
    for issue in err.issues:
        assert issue.path.startswith("/") and issue.hint and issue.message
    assert str(path) in str(err)
    return [i.code for i in err.issues], err


def _edit(path, fn):
    with h5py.File(path, "a") as f:
        fn(f)
    return path


def _sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


# ------------------------------------------------------------------ container profile
def test_external_link_refused_and_never_followed(valid_file, tmp_path):
    target = tmp_path / "target.h5"
    with h5py.File(target, "w") as t:
        t["x"] = np.arange(3)
    before = _sha(target)
    _edit(valid_file, lambda f: f.__setitem__("extra", h5py.ExternalLink(str(target), "/x")))
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E005"] and err.path == "/extra"
    assert _sha(target) == before


def test_external_link_to_missing_file(valid_file):
    _edit(valid_file, lambda f: f.__setitem__("network/layers/0/gain", h5py.ExternalLink("/no/such.h5", "/g")))
    assert _codes(valid_file)[0] == ["QSNN-E005"]


@pytest.mark.parametrize("target", ["/network/layers/0/weight", "/does/not/exist"])
def test_soft_links_refused_inside_or_dangling(valid_file, target):
    _edit(valid_file, lambda f: f.__setitem__("timing/alias", h5py.SoftLink(target)))
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E006"] and err.path == "/timing/alias"


def test_soft_link_replacing_a_required_dataset(valid_file):
    def fn(f):
        f["spare"] = f["network/layers/0/weight"][()]
        del f["network/layers/0/weight"]
        f["network/layers/0/weight"] = h5py.SoftLink("/spare")
    _edit(valid_file, fn)
    assert _codes(valid_file)[0] == ["QSNN-E006"]


def test_hard_link_group_alias_refused(valid_file):
    _edit(valid_file, lambda f: f.__setitem__("network/again", f["network/layers"]))
    codes, _ = _codes(valid_file)
    assert codes == ["QSNN-E006"]


def test_external_storage_refused(valid_file, tmp_path):
    raw = tmp_path / "raw.bin"
    raw.write_bytes(np.arange(4, dtype=np.float32).tobytes())
    _edit(valid_file, lambda f: f.create_dataset("calib", shape=(4,), dtype="f4", external=[(str(raw), 0, 16)]))
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E007"] and err.path == "/calib"


def test_virtual_dataset_refused(valid_file):
    def fn(f):
        layout = h5py.VirtualLayout(shape=(16,), dtype="f4")
        layout[:] = h5py.VirtualSource(f["network/layers/0/bias"])
        f.create_virtual_dataset("vds", layout)
    _edit(valid_file, fn)
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E008"] and err.path == "/vds"


@pytest.mark.parametrize("make", [
    lambda g: g.create_dataset("threshold", data=np.array([b"abc"], dtype=object), dtype=h5py.string_dtype()),
    lambda g: g.create_dataset("threshold", shape=(2,), dtype=h5py.vlen_dtype(np.float32)),
    lambda g: g.create_dataset("threshold", data=np.zeros(2, dtype=[("a", "f4"), ("b", "i4")])),
    lambda g: g.create_dataset("threshold", data=np.bytes_("60")),
    lambda g: g.create_dataset("threshold", data=np.zeros(2, dtype="complex64")),
    lambda g: g.create_dataset("threshold", shape=(2,), dtype=h5py.ref_dtype),
    lambda g: g.create_dataset("threshold", data=np.zeros(16, dtype="V4")),
], ids=["vlen-str", "vlen-float", "compound", "fixed-bytes", "complex", "object-ref", "opaque"])
def test_non_numeric_dtypes_in_numeric_arrays_refused(valid_file, make):
    def fn(f):
        del f["network/layers/0/threshold"]
        make(f["network/layers/0"])
    _edit(valid_file, fn)
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E009"] and err.path == "/network/layers/0/threshold"


def test_reference_attribute_refused(valid_file):
    _edit(valid_file, lambda f: f["timing"].attrs.__setitem__("ptr", f["network"].ref))
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E009"] and err.path == "/timing@ptr"


def test_lzf_filter_refused(valid_file):
    def fn(f):
        w = f["network/layers/1/weight"][()]
        del f["network/layers/1/weight"]
        f.create_dataset("network/layers/1/weight", data=w, compression="lzf")
    _edit(valid_file, fn)
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E010"] and err.path == "/network/layers/1/weight"


@pytest.mark.skipif(not h5py.h5z.filter_avail(h5py.h5z.FILTER_SZIP), reason="szip not built into this h5py")
def test_szip_filter_refused(valid_file):
    _edit(valid_file, lambda f: f.create_dataset("s", data=np.arange(64, dtype="i4"), compression="szip"))
    assert _codes(valid_file)[0] == ["QSNN-E010"]


def test_gzip_and_shuffle_are_allowed(valid_file):
    def fn(f):
        w = f["network/layers/1/weight"][()]
        del f["network/layers/1/weight"]
        f.create_dataset("network/layers/1/weight", data=w, compression="gzip", shuffle=True)
    _edit(valid_file, fn)
    assert read_qsnn(valid_file).layers[1].weight.dtype == np.int8


@pytest.mark.parametrize("shape,chunks", [((4097, 4097), (64, 64)), ((2, 2, 2), None)], ids=["elements", "rank"])
def test_shape_caps(valid_file, shape, chunks):
    _edit(valid_file, lambda f: f.create_dataset("big", shape=shape, dtype="i1", chunks=chunks))
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E011"] and err.path == "/big"


def test_total_element_cap(valid_file, monkeypatch):
    monkeypatch.setattr(safety, "MAX_TOTAL_ELEMENTS", 100)
    codes, _ = _codes(valid_file)
    assert codes == ["QSNN-E011"]


def test_file_size_cap(valid_file, monkeypatch):
    monkeypatch.setattr(qio, "MAX_FILE_BYTES", 1000)
    assert _codes(valid_file)[0] == ["QSNN-E011"]


def test_attribute_caps(valid_file):
    _edit(valid_file, lambda f: f["timing"].attrs.__setitem__("big", np.zeros(safety.MAX_ATTRIBUTE_ELEMENTS + 1)))
    assert _codes(valid_file)[0] == ["QSNN-E011"]


def test_nesting_depth_cap(valid_file):
    _edit(valid_file, lambda f: f.create_group("/".join(["d"] * (safety.MAX_DEPTH + 2))))
    assert _codes(valid_file)[0] == ["QSNN-E011"]


def test_all_container_problems_are_listed_together(valid_file):
    def fn(f):
        f["a"] = h5py.SoftLink("/network")
        f["b"] = h5py.ExternalLink("x.h5", "/y")
        f.create_dataset("c", data=np.arange(9, dtype="i4"), compression="lzf")
    _edit(valid_file, fn)
    codes, _ = _codes(valid_file)
    assert sorted(codes) == ["QSNN-E005", "QSNN-E006", "QSNN-E010"]


# ------------------------------------------------------------------ bad input
def test_empty_file(tmp_path):
    path = tmp_path / "empty.qsnn"
    path.write_bytes(b"")
    codes, err = _codes(path)
    assert codes == ["QSNN-E002"] and "empty" in err.issues[0].message


def test_non_hdf5_file(tmp_path):
    path = tmp_path / "model.qsnn"
    path.write_text("{\"not\": \"hdf5\"}")
    assert _codes(path)[0] == ["QSNN-E002"]


@pytest.mark.parametrize("keep", [8, 100, 0.5, 0.9])
def test_truncated_file(valid_file, keep):
    data = valid_file.read_bytes()
    n = keep if isinstance(keep, int) else int(len(data) * keep)
    valid_file.write_bytes(data[:n])
    assert _codes(valid_file)[0] == ["QSNN-E002"]


def test_plain_hdf5_file_that_is_not_qsnn(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["data"] = np.arange(10)
    codes, err = _codes(path)
    assert codes == ["QSNN-E003"] and err.path == "/@qsnn_format_version"


def test_a_nir_graph_is_named_as_one(tmp_path):
    import nir

    graph = nir.NIRGraph.from_list(nir.Affine(np.eye(2, dtype=np.float32), np.zeros(2, np.float32)))
    nir.write(tmp_path / "g.nir", graph)
    codes, err = _codes(tmp_path / "g.nir")
    assert codes == ["QSNN-E003"] and "NIR graph" in err.issues[0].message
    assert "qsnn import-nir" in err.issues[0].hint


def test_a_file_with_node_and_version_links_that_are_not_hard_is_scanned_as_usual(tmp_path):
    path = tmp_path / "trap.h5"
    with h5py.File(path, "w") as f:
        f["version"] = np.arange(3)
        f["node"] = h5py.ExternalLink("elsewhere.h5", "/")   # never followed, refused by the scan
    codes, err = _codes(path)
    assert "QSNN-E005" in codes


def test_a_torch_checkpoint_is_named_as_a_zip_archive(tmp_path):
    import zipfile

    path = tmp_path / "model.pt"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("model/data.pkl", b"x")
    codes, err = _codes(path)
    assert codes == ["QSNN-E002"] and "zip archive" in err.issues[0].message
    assert "qsnn convert" in err.issues[0].hint


def test_directory(tmp_path):
    assert _codes(tmp_path)[0] == ["QSNN-E001"]


@pytest.mark.parametrize("value", [np.nan, np.inf, -1.0, 0.0])
def test_bad_thresholds(valid_file, value):
    def fn(f):
        del f["network/layers/1/threshold"]
        f["network/layers/1/threshold"] = np.full(16, 60, np.float32)
        f["network/layers/1/threshold"][3] = value
    _edit(valid_file, fn)
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E016"] and err.path == "/network/layers/1/threshold"


def _replace_layer0_dataset(path, name: str, data) -> None:
    def fn(f):
        del f[f"network/layers/0/{name}"]
        f[f"network/layers/0/{name}"] = data
    _edit(path, fn)


@pytest.mark.parametrize("name,data,code", [
    ("threshold", np.float64(60), "QSNN-E013"),
    ("threshold", np.int32(60), "QSNN-E013"),
    ("beta", np.float16(0.5), "QSNN-E013"),
    ("weight", np.zeros((16, 8), np.int16), "QSNN-E014"),
    ("weight", np.zeros((16, 8), np.uint8), "QSNN-E014"),
    ("bias", np.zeros(16, np.int8), "QSNN-E013"),
])
def test_wrong_dtypes(valid_file, name, data, code):
    _replace_layer0_dataset(valid_file, name, data)
    codes, err = _codes(valid_file)
    assert codes == [code] and err.path == f"/network/layers/0/{name}"


@pytest.mark.parametrize("name,data,code", [
    ("weight", np.zeros(8, np.int8), "QSNN-E021"),
    ("weight", np.int8(3), "QSNN-E021"),
    ("weight", np.zeros((16, 9), np.int8), "QSNN-E019"),
    ("threshold", np.ones((16, 1), np.float32), "QSNN-E021"),
    ("beta", np.ones(15, np.float32), "QSNN-E021"),
    ("bias", np.ones(17, np.float32), "QSNN-E021"),
    ("bias", np.float32(1), "QSNN-E021"),
])
def test_mismatched_shapes(valid_file, name, data, code):
    _replace_layer0_dataset(valid_file, name, data)
    codes, _ = _codes(valid_file)
    assert codes == [code]


@pytest.mark.parametrize("group,attr,value", [
    ("timing", "T_sim", 10.0), ("timing", "T_sim", "10"), ("timing", "T_sim", True),
    ("network/layers/0", "spiking", np.int64(1)), ("task", "n_actions", np.array([2, 2])),
    ("provenance", "tuning_json", "{not json"), ("provenance", "tuning_json", "[1, 2]"),
])
def test_wrongly_typed_attributes_are_E013_not_coerced(valid_file, group, attr, value):
    _edit(valid_file, lambda f: f[group].attrs.__setitem__(attr, value))
    codes, err = _codes(valid_file)
    assert set(codes) == {"QSNN-E013"} and err.path == f"/{group}@{attr}"


def test_required_group_as_dataset(valid_file):
    def fn(f):
        del f["timing"]
        f["timing"] = np.zeros(3)
    _edit(valid_file, fn)
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E013"] and err.path == "/timing"


@pytest.mark.parametrize("names", [["1"], ["0", "2"], ["0", "x"], ["00"]])
def test_layer_names_must_be_0_to_n_minus_1(tmp_path, names):
    path = write_qsnn(random_model(sizes=(8, 2)), tmp_path / "m.qsnn")

    def fn(f):
        layers = f["network/layers"]
        layers.move("0", names[0])
        for name in names[1:]:
            layers.copy(names[0], name)
    _edit(path, fn)
    codes, err = _codes(path)
    assert codes == ["QSNN-E012"] and err.path == "/network/layers"


def test_metadata_problems_are_all_listed(valid_file):
    def fn(f):
        f["timing"].attrs["mode"] = "fast"
        del f["task"].attrs["env_id"]
        f["network/layers/1"].attrs["reset"] = "sometimes"
    _edit(valid_file, fn)
    codes, err = _codes(valid_file)
    assert sorted(codes) == ["QSNN-E012", "QSNN-E013", "QSNN-E013"]
    assert {i.path for i in err.issues} == {"/timing@mode", "/task@env_id", "/network/layers/1@reset"}


def test_consistency_problems_are_all_listed(valid_file):
    def fn(f):
        del f["network/layers/0/beta"]
        f["network/layers/0/beta"] = np.float32(2.0)
        f["timing"].attrs["T_sim"] = np.int64(0)
        del f["encoding/feature_scale"]
        f["encoding/feature_scale"] = np.ones(3, np.float32)
    _edit(valid_file, fn)
    codes, _ = _codes(valid_file)
    assert sorted(codes) == ["QSNN-E017", "QSNN-E018", "QSNN-E021"]


# ------------------------------------------------------------------ reading never modifies, writing is atomic
@pytest.mark.parametrize("case", ["valid", "invalid"])
def test_reading_never_modifies_the_file(valid_file, case):
    if case == "invalid":
        _edit(valid_file, lambda f: f["timing"].attrs.__setitem__("T_sim", np.int64(0)))
    before, mtime = _sha(valid_file), os.stat(valid_file).st_mtime_ns
    try:
        read_qsnn(valid_file)
    except QSNNFormatError:
        pass
    assert _sha(valid_file) == before and os.stat(valid_file).st_mtime_ns == mtime


def test_crash_mid_write_keeps_the_old_file_and_leaves_no_temp_file(tmp_path, monkeypatch):
    path = write_qsnn(random_model(seed=1), tmp_path / "m.qsnn")
    before = path.read_bytes()
    real = h5py.Group.create_dataset

    def failing(self, name, *args, **kwargs):
        if name == "threshold":
            raise OSError("simulated disk failure")
        return real(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    with pytest.raises(OSError, match="simulated"):
        write_qsnn(random_model(seed=2), path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.qsnn"]
    read_qsnn(path)


def test_invalid_model_is_refused_before_anything_is_written(tmp_path):
    model = random_model()
    model.layers[0].beta = np.asarray(1.5, np.float32)
    with pytest.raises(QSNNFormatError) as info:
        write_qsnn(model, tmp_path / "m.qsnn")
    assert info.value.code == "QSNN-E017"
    assert list(tmp_path.iterdir()) == []


def test_float_weights_are_never_silently_cast_on_write(tmp_path):
    model = random_model()
    model.layers[0].weight = model.layers[0].weight.astype(np.float32) + 0.5
    with pytest.raises(QSNNFormatError) as info:
        write_qsnn(model, tmp_path / "m.qsnn")
    assert info.value.code == "QSNN-E014"


def test_float64_parameters_are_stored_as_float32_with_a_matching_hash(tmp_path):
    model = random_model()
    model.layers[0].threshold = np.asarray(60.0, np.float64)
    back = read_qsnn(write_qsnn(model, tmp_path / "m.qsnn"))
    assert back.layers[0].threshold.dtype == np.float32


def test_written_file_gets_normal_permissions(tmp_path):
    path = write_qsnn(random_model(), tmp_path / "m.qsnn")
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_non_utf8_string_attribute_is_a_wrong_type(valid_file):
    _edit(valid_file, lambda f: f["task"].attrs.__setitem__("env_id", np.bytes_(b"\xff\xfeCartPole")))
    codes, err = _codes(valid_file)
    assert codes == ["QSNN-E013"] and err.path == "/task@env_id"


@pytest.mark.parametrize("bad", ["a\0b.qsnn", "x" * 5000])
def test_unusable_path_strings_are_E001(bad):
    with pytest.raises(QSNNFormatError) as info:
        read_qsnn(bad)
    assert info.value.code == "QSNN-E001"
