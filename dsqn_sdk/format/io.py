"""Read and write .qsnn files (HDF5).

Reading runs the container safety scan before any data is read, then parses
metadata with pydantic and arrays with numpy, then checks consistency. Every
failure is a :class:`QSNNFormatError`. Writing is atomic.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from pydantic import BaseModel, ValidationError

from .errors import FormatIssue, QSNNFormatError
from .model import (
    FORMAT_VERSION,
    SUPPORTED_MAJOR,
    Decoding,
    Encoding,
    Layer,
    LayerMeta,
    Metadata,
    Provenance,
    QSNNModel,
    Quantization,
    RootMeta,
    Task,
    Timing,
)
from .safety import scan_container
from .validate import validate_model

# group path -> pydantic model of its attributes
_GROUPS: dict[str, type[BaseModel]] = {
    "/quantization": Quantization,
    "/timing": Timing,
    "/encoding": Encoding,
    "/decoding": Decoding,
    "/task": Task,
    "/provenance": Provenance,
}
_REQUIRED_GROUPS = ("/network", "/network/layers", "/quantization", "/timing", "/encoding", "/task")
_LAYER_DATASETS = ("weight", "threshold", "beta", "bias")
_JSON_ATTRS = {"tuning": "tuning_json"}  # list-of-records fields stored as one JSON string


# ----------------------------------------------------------------------------- attributes
def _attr_to_py(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        return [_attr_to_py(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _py_to_attr(value: Any) -> Any:
    if isinstance(value, bool):
        return np.bool_(value)
    if isinstance(value, int):
        return np.int64(value)
    if isinstance(value, float):
        return np.float64(value)
    if isinstance(value, list):
        if all(isinstance(v, str) for v in value) and value:
            return np.array(value, dtype=h5py.string_dtype("utf-8"))
        return np.asarray(value, dtype=np.float64)
    return value


def _model_attrs(model: BaseModel) -> dict[str, Any]:
    """Attributes to write for one pydantic group model (None fields are omitted)."""
    out: dict[str, Any] = {}
    for name, info in type(model).model_fields.items():
        value = getattr(model, name)
        key = info.alias or name
        if value is None:
            continue
        if name in _JSON_ATTRS:
            out[_JSON_ATTRS[name]] = json.dumps([v.model_dump(exclude_none=True) for v in value])
            continue
        out[key] = _py_to_attr(value)
    return out


def _known_attr_names(model_cls: type[BaseModel]) -> set[str]:
    names = set()
    for name, info in model_cls.model_fields.items():
        names.add(_JSON_ATTRS.get(name, info.alias or name))
    return names


def _parse_group(obj: h5py.Group | h5py.Dataset, model_cls: type[BaseModel], path: str,
                 extras: dict[str, Any], issues: list[FormatIssue]) -> BaseModel | None:
    known = _known_attr_names(model_cls)
    raw: dict[str, Any] = {}
    for key in obj.attrs:
        value = _attr_to_py(obj.attrs[key])
        if key in known:
            raw[key] = value
        else:
            extras[f"{path}@{key}"] = obj.attrs[key]
    for name, jkey in _JSON_ATTRS.items():
        if jkey in raw:
            try:
                raw[name] = json.loads(raw.pop(jkey))
            except (TypeError, ValueError):
                issues.append(FormatIssue("QSNN-E013", f"{path}@{jkey}", "attribute is not valid JSON",
                                          "rewrite the tuning history as a JSON list of records"))
                return None
    try:
        return model_cls.model_validate(raw)
    except ValidationError as exc:
        for err in exc.errors():
            loc = ".".join(str(p) for p in err["loc"]) or "?"
            code = "QSNN-E012" if err["type"] == "missing" else "QSNN-E013"
            issues.append(FormatIssue(code, f"{path}@{loc}", err["msg"],
                                      f"set attribute '{loc}' as spec/qsnn-format.md defines it"))
        return None


# ----------------------------------------------------------------------------- reading
def _check_version(root: h5py.Group, issues: list[FormatIssue]) -> None:
    raw = root.attrs.get("qsnn_format_version")
    version = _attr_to_py(raw) if raw is not None else None
    if not isinstance(version, str) or not _is_version(version):
        issues.append(FormatIssue("QSNN-E003", "/@qsnn_format_version",
                                  f"format version is {version!r}, expected 'MAJOR.MINOR'",
                                  "this is probably not a .qsnn file; write it with dsqn_sdk.write_qsnn"))
        raise QSNNFormatError(issues)
    major = int(version.split(".")[0])
    if major > SUPPORTED_MAJOR:
        issues.append(FormatIssue("QSNN-E004", "/@qsnn_format_version",
                                  f"file is qsnn format {version}; this reader supports {SUPPORTED_MAJOR}.x "
                                  f"(writes {FORMAT_VERSION})",
                                  "upgrade dsqn-sdk to a release that reads this major version"))
        raise QSNNFormatError(issues)


def _is_version(text: str) -> bool:
    parts = text.split(".")
    return len(parts) == 2 and all(p.isdigit() for p in parts)


def _read_array(group: h5py.Group, name: str, path: str, issues: list[FormatIssue]) -> np.ndarray | None:
    obj = group.get(name)
    if obj is None:
        return None
    if not isinstance(obj, h5py.Dataset):
        issues.append(FormatIssue("QSNN-E013", f"{path}/{name}", "expected a dataset, found a group",
                                  f"store '{name}' as a numeric dataset"))
        return None
    try:
        return np.asarray(obj[()])
    except (OSError, ValueError, TypeError) as exc:
        issues.append(FormatIssue("QSNN-E002", f"{path}/{name}", f"dataset cannot be read: {exc}",
                                  "the file is damaged; rewrite it from its source"))
        return None


def _collect_unknown(group: h5py.Group, path: str, known_children: set[str], extras: dict[str, Any]) -> None:
    """Store unknown child items (datasets, groups with their attributes) for rewrite."""
    for key in group:
        if key in known_children:
            continue
        child_path = f"{path.rstrip('/')}/{key}"
        obj = group[key]
        if isinstance(obj, h5py.Dataset):
            extras[child_path] = np.asarray(obj[()])
        else:
            extras[child_path] = None  # a group; its content follows
            _collect_unknown(obj, child_path, set(), extras)
        for akey in obj.attrs:
            extras[f"{child_path}@{akey}"] = obj.attrs[akey]


def _read_open(f: h5py.File, issues: list[FormatIssue]) -> QSNNModel:
    _check_version(f, issues)
    extras: dict[str, Any] = {}
    for gpath in _REQUIRED_GROUPS:
        if not isinstance(f.get(gpath), h5py.Group):
            issues.append(FormatIssue("QSNN-E012", gpath, "required group missing",
                                      f"add the group {gpath} (spec/qsnn-format.md)"))
    if issues:
        raise QSNNFormatError(issues)

    root = _parse_group(f, RootMeta, "/", extras, issues)
    groups: dict[str, BaseModel | None] = {}
    for gpath, model_cls in _GROUPS.items():
        obj = f.get(gpath)
        if obj is None:  # optional group: decoding, provenance
            groups[gpath] = model_cls()
            continue
        groups[gpath] = _parse_group(obj, model_cls, gpath, extras, issues)

    layers_group = f["/network/layers"]
    names = sorted(layers_group.keys(), key=lambda k: (not k.isdigit(), int(k) if k.isdigit() else 0, k))
    if not names or [n for n in names] != [str(i) for i in range(len(names))]:
        issues.append(FormatIssue("QSNN-E012", "/network/layers",
                                  f"layers must be named 0..n-1, found {names}",
                                  "name the layer groups 0, 1, 2, ... in order"))
        raise QSNNFormatError(issues)
    layers: list[Layer] = []
    for name in names:
        lpath = f"/network/layers/{name}"
        lgroup = layers_group[name]
        if not isinstance(lgroup, h5py.Group):
            issues.append(FormatIssue("QSNN-E012", lpath, "layer must be a group", "store each layer as a group"))
            continue
        meta = _parse_group(lgroup, LayerMeta, lpath, extras, issues)
        arrays = {n: _read_array(lgroup, n, lpath, issues) for n in _LAYER_DATASETS}
        for required in ("weight", "threshold", "beta"):
            if arrays[required] is None and not any(i.path == f"{lpath}/{required}" for i in issues):
                issues.append(FormatIssue("QSNN-E012", f"{lpath}/{required}", "required dataset missing",
                                          f"add the dataset {required}"))
        _collect_unknown(lgroup, lpath, set(_LAYER_DATASETS), extras)
        if meta is not None and all(arrays[r] is not None for r in ("weight", "threshold", "beta")):
            layers.append(Layer(meta=meta, weight=arrays["weight"], threshold=arrays["threshold"],
                                beta=arrays["beta"], bias=arrays["bias"]))
    feature_scale = _read_array(f["/encoding"], "feature_scale", "/encoding", issues)
    if feature_scale is None and not any(i.path == "/encoding/feature_scale" for i in issues):
        issues.append(FormatIssue("QSNN-E012", "/encoding/feature_scale", "required dataset missing",
                                  "add the per-feature scale dataset (float32, observation_size)"))
    for gpath in ("/", "/network", "/network/layers", *_GROUPS):
        obj = f.get(gpath)
        if obj is None:
            continue
        known = {"network", *(g.strip("/") for g in _GROUPS)} if gpath == "/" else set()
        if gpath == "/network":
            known = {"layers"}
            for akey in obj.attrs:
                extras[f"/network@{akey}"] = obj.attrs[akey]
        elif gpath == "/network/layers":
            continue
        elif gpath == "/encoding":
            known = {"feature_scale"}
        _collect_unknown(obj, gpath, known, extras)
    if issues or root is None or any(v is None for v in groups.values()):
        raise QSNNFormatError(issues or [FormatIssue("QSNN-E013", "/", "metadata invalid", "see above")])

    metadata = Metadata(root=root, quantization=groups["/quantization"], timing=groups["/timing"],
                        encoding=groups["/encoding"], decoding=groups["/decoding"], task=groups["/task"],
                        provenance=groups["/provenance"])
    return QSNNModel(metadata=metadata, layers=layers, feature_scale=feature_scale, extras=extras)


def read_qsnn(path: str | os.PathLike[str], *, verify_hash: bool = True) -> QSNNModel:
    """Read and validate a .qsnn file; raise :class:`QSNNFormatError` on any problem."""
    path = Path(path)
    fname = str(path)
    if not path.exists():
        raise QSNNFormatError(FormatIssue("QSNN-E001", "/", "file does not exist", "check the path"), fname)
    if not path.is_file():
        raise QSNNFormatError(FormatIssue("QSNN-E001", "/", "path is not a regular file",
                                          "pass a .qsnn file, not a directory"), fname)
    try:
        with open(path, "rb") as fh:
            signature = fh.read(8)
    except OSError as exc:
        raise QSNNFormatError(FormatIssue("QSNN-E001", "/", f"cannot read file: {exc.strerror}",
                                          "check the file's permissions"), fname) from None
    if signature != b"\x89HDF\r\n\x1a\n":
        raise QSNNFormatError(FormatIssue("QSNN-E002", "/", "not an HDF5 file (bad signature)",
                                          "pass a .qsnn file written by dsqn-sdk"), fname)
    issues: list[FormatIssue] = []
    try:
        with h5py.File(path, "r") as f:
            issues.extend(scan_container(f))
            if issues:
                raise QSNNFormatError(issues, fname)
            model = _read_open(f, issues)
    except QSNNFormatError as exc:
        exc.file = fname
        raise QSNNFormatError(exc.issues, fname) from None
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as exc:
        raise QSNNFormatError(FormatIssue("QSNN-E002", "/", f"HDF5 error: {exc}",
                                          "the file is truncated or corrupt; rewrite it from its source"),
                              fname) from None
    problems = validate_model(model, verify_hash=verify_hash)
    if problems:
        raise QSNNFormatError(problems, fname)
    return model


# ----------------------------------------------------------------------------- writing
def content_sha256(model: QSNNModel) -> str:
    """sha256 over the canonical bytes of every array (spec: 'Content hash')."""
    h = hashlib.sha256()

    def feed(name: str, arr: np.ndarray) -> None:
        a = np.ascontiguousarray(arr)
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        h.update(f"{name}|{a.dtype.str}|{list(a.shape)}|".encode())
        h.update(a.tobytes())

    for i, layer in enumerate(model.layers):
        for name in _LAYER_DATASETS:
            arr = getattr(layer, name)
            if arr is not None:
                feed(f"network/layers/{i}/{name}", arr)
    feed("encoding/feature_scale", model.feature_scale)
    return h.hexdigest()


def _write_attrs(obj: h5py.Group, attrs: dict[str, Any]) -> None:
    for key, value in attrs.items():
        obj.attrs[key] = value


def _write_open(f: h5py.File, model: QSNNModel) -> None:
    md = model.metadata
    _write_attrs(f, _model_attrs(md.root))
    net = f.create_group("network")
    layers = net.create_group("layers")
    for i, layer in enumerate(model.layers):
        g = layers.create_group(str(i))
        _write_attrs(g, _model_attrs(layer.meta))
        g.create_dataset("weight", data=np.asarray(layer.weight, dtype=np.int8))
        g.create_dataset("threshold", data=np.asarray(layer.threshold, dtype=np.float32))
        g.create_dataset("beta", data=np.asarray(layer.beta, dtype=np.float32))
        if layer.bias is not None:
            g.create_dataset("bias", data=np.asarray(layer.bias, dtype=np.float32))
    for gpath, model_cls in _GROUPS.items():
        group_model = {"/quantization": md.quantization, "/timing": md.timing, "/encoding": md.encoding,
                       "/decoding": md.decoding, "/task": md.task, "/provenance": md.provenance}[gpath]
        g = f.create_group(gpath)
        _write_attrs(g, _model_attrs(group_model))
    f["/encoding"].create_dataset("feature_scale", data=np.asarray(model.feature_scale, dtype=np.float32))
    # unknown optional items, preserved verbatim: groups first, then datasets, then attributes
    for key in sorted(k for k in model.extras if "@" not in k):
        value = model.extras[key]
        if value is None:
            f.require_group(key)
        elif key not in f:
            f.create_dataset(key, data=value)
    for key, value in model.extras.items():
        if "@" in key:
            opath, akey = key.split("@", 1)
            f.require_group(opath) if opath not in f else None
            f[opath or "/"].attrs[akey] = value


def write_qsnn(model: QSNNModel, path: str | os.PathLike[str], *, with_hash: bool = True) -> Path:
    """Validate ``model`` and write it atomically to ``path``.

    The file is written to a temporary file in the same folder, flushed and
    fsynced, then renamed over ``path``: a crash leaves either the old file or
    the new one, never a half-written one.
    """
    path = Path(path)
    if with_hash:
        model.metadata.root.content_sha256 = content_sha256(model)
    problems = validate_model(model, verify_hash=False)
    if problems:
        raise QSNNFormatError(problems, str(path))
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            _write_open(f, model)
        with open(tmp, "rb+") as fh:
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        try:
            dir_fd = os.open(folder, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)
        except OSError:
            pass
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
