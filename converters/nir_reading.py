"""Safe reading of untrusted NIR files: container scan first, then a parse in a time-limited child process.

A NIR file is HDF5 written by ``nir.write``, and ``nir.read`` walks it with h5py
straight through: it follows external links (another file's data, or a FIFO that
blocks forever), reads external raw storage and loads a dataset of any size
before anything is checked. :func:`read_nir_file` instead

1. checks the path (a regular file, the HDF5 signature, at most
   ``MAX_FILE_BYTES``) without opening anything else;
2. scans the container with the ``.qsnn`` safety scan
   (:func:`dsqn_sdk.format.safety.scan_container`: no external or soft links, no
   external storage, no virtual datasets, whitelisted filters, shape and total
   size caps), which reads no data; NIR's string datasets (``type``, ``edges``,
   ``version``, metadata strings) are the one addition, allowed when small;
3. only then reads the values and builds the graph with ``type_check=False`` (the
   files norse, rockpool and sinabs write fail nir's strict type check); the
   bridge checks the shapes itself.

By default steps 1-3 run in a child process (``python -P -m
dsqn_converters.nir_reading``, :func:`dsqn_sdk.format.isolation.safe_python`) with a
time limit, as ``qsnn check`` does for ``.qsnn`` files; strings are capped as in the
``.qsnn`` reader (:func:`dsqn_sdk.format.safety.check_string`, ``QSNN-E030``). Every failure is a :class:`NIRReadError` whose message is one
line starting with a stable code: the ``QSNN-E0xx`` codes of the ``.qsnn`` format
for container problems, ``NIR-E1xx`` (:data:`NIR_ERROR_CODES`) for graph problems.
"""

from __future__ import annotations

import base64
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from dsqn_sdk.format.safety import MODEL_FILE_KINDS, model_file_kind

from .float_network import ConversionError

DEFAULT_TIMEOUT_S = 30.0
"""time limit of the child process that reads a NIR file"""
CHILD_MEMORY_BYTES = 3 * 1024**3
"""address-space limit of the reading child process (a decompression bomb fails there, not here)"""

#: code -> short title. Append only; never renumber or reuse a code.
NIR_ERROR_CODES: dict[str, str] = {
    "NIR-E101": "not a NIR graph (no /node group, no type, or a type that is not a NIR node)",
    "NIR-E102": "a NIR node's fields do not match its type (missing or unknown parameter)",
    "NIR-E103": "node type outside the supported chain (Linear|Affine) -> (LIF|IF|LI|I)",
    "NIR-E104": "the graph is not a single feed-forward chain (branch, cycle, recurrent edge, stray node)",
    "NIR-E105": "array shapes do not chain (weight, neuron parameters, Input/Output shape)",
    "NIR-E106": "parameter value outside what a .qsnn model can hold (non-finite, tau <= 0, v_leak != 0, ...)",
    "NIR-E107": "metadata['qsnn'] is malformed or invalid",
    "NIR-E108": "a setting NIR has no field for (T_sim, env_id) is neither in metadata['qsnn'] nor given",
}


class NIRReadError(ConversionError):
    """A NIR file cannot be read safely or converted; ``code`` is a QSNN-E0xx or NIR-E1xx code."""

    def __init__(self, code: str, message: str, *, file: str | None = None, layer: str | None = None):
        self.code = code
        self.file = file
        where = f"{file}: " if file else ""
        node = f" (node {layer})" if layer else ""
        self.detail = message
        ValueError.__init__(self, f"{where}{code}{node}: {message}")
        self.layer = layer


def nir_error(code: str, message: str, *, layer: str | None = None) -> NIRReadError:
    if code not in NIR_ERROR_CODES:
        raise ValueError(f"undocumented NIR error code {code}")
    return NIRReadError(code, message, layer=layer)


# ----------------------------------------------------------------------------- container checks
def _path_problem(path: Path) -> tuple[str, str] | None:
    """(code, message) for a path that is not a plain, small HDF5 file; checked before HDF5 opens it."""
    from dsqn_sdk.format.safety import HDF5_SIGNATURE, MAX_FILE_BYTES
    from dsqn_sdk.input_files import UnsafeInputError, regular_file

    try:
        regular_file(path, "path", limit=MAX_FILE_BYTES)
    except UnsafeInputError as exc:
        try:
            too_big = path.stat().st_size > MAX_FILE_BYTES
        except OSError:
            too_big = False
        return ("QSNN-E011" if too_big else "QSNN-E001"), str(exc)
    try:
        with open(path, "rb") as fh:
            signature = fh.read(len(HDF5_SIGNATURE))
    except OSError as exc:
        return "QSNN-E001", f"cannot read file: {exc.strerror}"
    if signature != HDF5_SIGNATURE:
        return "QSNN-E002", "not an HDF5 file (bad signature at byte 0)"
    return None


WRITER_DT_RTOL = 1e-4
"""how closely the dt a library's nodes imply must agree across neurons, nodes and a given --dt"""


def node_dt(dts: np.ndarray, key: str, implied_by: str, rule: str) -> float:
    """The one dt a node's per-neuron implied ``dts`` agree on; NIR-E106 ("``implied_by`` dt from a to b
    across neurons; ``rule``") if they do not."""
    if not np.allclose(dts, dts[0], rtol=WRITER_DT_RTOL):
        raise nir_error("NIR-E106", f"{implied_by} dt from {dts.min():.6g} to {dts.max():.6g} across neurons; "
                        f"{rule}", layer=key)
    return float(np.median(dts))


def agreed_dt(node_dts: dict[str, float], dt: float | None, convention: str) -> float:
    """The graph's dt: ``dt`` if given, else the nodes' median; every node must fit it (NIR-E106 naming
    the node, with ``convention`` saying how the writer encodes dt)."""
    found = float(np.median(list(node_dts.values())))
    want = found if dt is None else dt
    for key, value in node_dts.items():
        if not np.isclose(value, want, rtol=WRITER_DT_RTOL):
            raise nir_error("NIR-E106", f"{convention} dt = {value:.6g}, not {want:.6g} (give --dt {value:.6g}, or "
                            "omit --dt)", layer=key)
    return want


def _string_dataset_ok(f, issue) -> bool:
    """True when a QSNN-E009 issue is one of NIR's own small string datasets, which NIR files may hold."""
    import h5py

    from dsqn_sdk.format.safety import MAX_ATTRIBUTE_ELEMENTS, MAX_STRING_BYTES

    if issue.code != "QSNN-E009" or "@" in issue.path:
        return False
    ds = f.get(issue.path, getlink=False)
    if not isinstance(ds, h5py.Dataset) or h5py.check_string_dtype(ds.dtype) is None:
        return False
    shape = ds.shape or ()
    n = int(np.prod(shape, dtype=np.float64))
    fixed = h5py.check_string_dtype(ds.dtype).length  # None for variable-length strings
    return len(shape) <= 2 and n <= MAX_ATTRIBUTE_ELEMENTS and (fixed is None or fixed <= MAX_STRING_BYTES)


def scan_nir_container(f) -> list:
    """Every container-level problem of an open NIR file (a list of FormatIssue; empty when safe)."""
    from dsqn_sdk.format.safety import scan_container

    return [issue for issue in scan_container(f) if not _string_dataset_ok(f, issue)]


# ----------------------------------------------------------------------------- reading values
def _decode(value: Any, where: str) -> Any:
    if isinstance(value, bytes):
        from dsqn_sdk.format.safety import check_string

        issue = check_string(value, where)
        if issue is not None:
            raise NIRReadError(issue.code, f"at {issue.path}: {issue.message}")
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray) and value.dtype.kind == "O":
        return np.vectorize(lambda v: _decode(v, where), otypes=[object])(value).astype(str)
    return value


def _group_to_dict(group) -> dict[str, Any]:
    """The values under a scanned group, as nir.read's hdf2dict gives them (strings decoded)."""
    import h5py

    out: dict[str, Any] = {}
    for key, item in group.items():
        if isinstance(item, h5py.Group):
            out[key] = _group_to_dict(item)
        else:
            out[key] = _decode(item[()], item.name)
    return out


def _graph_from_dict(data: dict[str, Any]):
    """nir.NIRGraph from the raw dict, without nir's strict type check; NIRReadError for a bad graph."""
    import nir

    def build(d: dict[str, Any], where: str):
        kind = d.get("type")
        if not isinstance(kind, str):
            raise nir_error("NIR-E101", f"node at {where} has no 'type' string")
        cls = getattr(nir, kind, None)
        if not (isinstance(cls, type) and issubclass(cls, nir.NIRNode)):
            raise nir_error("NIR-E101", f"node type {kind!r} is not a NIR node type", layer=where)
        if kind == "NIRGraph":
            nodes = d.get("nodes")
            if not isinstance(nodes, dict):
                raise nir_error("NIR-E101", "graph has no 'nodes' group", layer=where)
            edges = np.asarray(d.get("edges", np.zeros((0, 2), str)))
            if edges.size and (edges.ndim != 2 or edges.shape[1] != 2):
                raise nir_error("NIR-E105", f"edges have shape {edges.shape}, expected (n, 2)", layer=where)
            built = {name: build(sub, name) for name, sub in nodes.items()}
            try:
                return nir.NIRGraph(nodes=built, edges=[(str(a), str(b)) for a, b in edges.reshape(-1, 2)],
                                    metadata=d.get("metadata", {}), type_check=False)
            except Exception as exc:  # nir raises bare AssertionError/TypeError for a bad graph
                raise nir_error("NIR-E104", f"{type(exc).__name__}: {exc}", layer=where) from None
        fields = {k: v for k, v in d.items() if k != "type"}
        try:
            return cls.from_dict({"type": kind, **fields})
        except Exception as exc:
            raise nir_error("NIR-E102", f"{kind}: {type(exc).__name__}: {exc}", layer=where) from None

    if "node" not in data or not isinstance(data["node"], dict):
        raise nir_error("NIR-E101", "the file has no /node group (not written by nir.write)")
    graph = build(data["node"], "node")
    if not isinstance(graph, nir.NIRGraph):
        raise nir_error("NIR-E101", f"/node is a {type(graph).__name__}, not a NIRGraph")
    return graph


def _read_raw(path: Path) -> dict[str, Any]:
    """Path check, container scan, then the values: the raw dict of the file (NIRReadError on any problem)."""
    import h5py

    problem = _path_problem(path)
    if problem is not None:
        raise NIRReadError(*problem)
    try:
        with h5py.File(path, "r", locking=False) as f:
            issues = scan_nir_container(f)
            if issues:
                first = issues[0]
                more = f" (+{len(issues) - 1} more)" if len(issues) > 1 else ""
                raise NIRReadError(first.code, f"at {first.path}: {first.message}{more} (hint: {first.hint})")
            return _group_to_dict(f)
    except NIRReadError:
        raise
    except Exception as exc:  # h5py raises OSError/KeyError/RuntimeError... for corrupt files
        raise NIRReadError("QSNN-E002", f"HDF5 error: {type(exc).__name__}: {' '.join(str(exc).split())[:160]}") \
            from None


# ----------------------------------------------------------------------------- child process
def _encode(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _encode(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "USO":
            return {"__array__": value.astype(str).tolist(), "dtype": "str", "shape": list(value.shape)}
        raw = base64.b64encode(np.ascontiguousarray(value).tobytes()).decode("ascii")  # exact and compact
        return {"__array__": raw, "dtype": value.dtype.str, "shape": list(value.shape)}
    if isinstance(value, np.generic):
        return _encode(np.asarray(value))
    return value


def _decode_json(value: Any) -> Any:
    if isinstance(value, dict):
        if "__array__" in value:
            if value["dtype"] == "str":
                return np.asarray(value["__array__"], dtype=str).reshape(value["shape"])
            data = base64.b64decode(value["__array__"])
            return np.frombuffer(data, dtype=np.dtype(value["dtype"])).reshape(value["shape"]).copy()
        return {k: _decode_json(v) for k, v in value.items()}
    return value


def _child_command(path: Path) -> list[str]:
    """The reading child: a Python that imports nothing from the working directory (as the .qsnn reader's)."""
    from dsqn_sdk.format.isolation import safe_python

    return [*safe_python(), "-m", "dsqn_converters.nir_reading", os.fspath(path)]


def _read_in_child(path: Path, timeout_s: float) -> dict[str, Any]:
    from dsqn_sdk.format.isolation import safe_child_env

    cmd = _child_command(path)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL,
                              env=safe_child_env())
    except subprocess.TimeoutExpired:
        raise NIRReadError("QSNN-E002", f"reading did not finish within {timeout_s:g} s (a corrupt or hostile "
                           "file)") from None
    if proc.returncode < 0:
        raise NIRReadError("QSNN-E002", f"the HDF5 library crashed reading the file (signal {-proc.returncode})")
    try:
        doc = json.loads(proc.stdout)
    except ValueError:
        raise NIRReadError("QSNN-E002", f"internal reader error: the reading process gave no result (exit "
                           f"{proc.returncode}): {proc.stderr.strip()[-200:]}") from None
    if "error" in doc:
        raise NIRReadError(doc["error"]["code"], doc["error"]["message"], layer=doc["error"].get("layer"))
    return _decode_json(doc["data"])


def read_nir_file(path: str | os.PathLike[str], *, timeout_s: float | None = DEFAULT_TIMEOUT_S):
    """The nir.NIRGraph in ``path``, read safely; NIRReadError (one line with a code) on any problem.

    ``timeout_s=None`` reads in this process (still scanned first; no protection against a hang).
    """
    p = Path(path)
    try:
        raw = _read_raw(p) if timeout_s is None else _read_in_child(p, timeout_s)
        graph = _graph_from_dict(raw)
    except NIRReadError as exc:
        # what else the file is, when it is not NIR: only for a file HDF5 opened, or one that is not HDF5
        # (never after a time-out: that file is not opened again here)
        wrong_kind = exc.code == "NIR-E101" or exc.detail.startswith("not an HDF5 file")
        kind = model_file_kind(p) if wrong_kind else None
        detail = exc.detail + (f": it is {MODEL_FILE_KINDS[kind]}" if kind not in (None, "nir") else "")
        raise NIRReadError(exc.code, detail, file=str(path), layer=exc.layer) from None
    return graph


def _main(argv: list[str]) -> int:
    """Child entry: print {"data": raw dict} or {"error": {...}} as JSON."""
    if len(argv) != 1:
        print("usage: python -m dsqn_converters.nir_reading FILE", file=sys.stderr)
        return 2
    try:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (CHILD_MEMORY_BYTES, CHILD_MEMORY_BYTES))
    except (ImportError, ValueError, OSError):  # not on every platform
        pass
    try:
        doc: dict[str, Any] = {"data": _encode(_read_raw(Path(argv[0])))}
    except NIRReadError as exc:
        doc = {"error": {"code": exc.code, "message": exc.detail, "layer": exc.layer}}
    print(json.dumps(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
