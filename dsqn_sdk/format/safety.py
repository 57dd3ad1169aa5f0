"""Container safety scan: refuse hostile HDF5 features before any data is read.

The scan walks every link with ``getlink=True`` (it never follows one) and
inspects metadata only: link kinds, dataset dtype, shape, storage layout and
filters, attribute dtype and shape. It reads no dataset or attribute values.
The caps and the filter whitelist are part of the spec ("Safe-reading profile").
Byte budgets are computed from the declared shape and element size, i.e. the
size of the data *after* decompression, so a small compressed dataset that
inflates to gigabytes is refused before a byte of it is read.

A reader of another HDF5-based format (NIR) can reuse the scan with its own
:class:`ReadLimits`: ``scan_container(f, limits=ReadLimits(max_depth=...))``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import h5py
import numpy as np

from .errors import FormatIssue

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
"""A .qsnn file starts with the HDF5 signature at byte 0 (no user block)."""
ZIP_SIGNATURE = b"PK\x03\x04"
"""The start of a zip archive, the form of a torch checkpoint: named in the error, as the likely mix-up."""
MODEL_FILE_KINDS = {
    "qsnn": "a .qsnn file, which `qsnn run` and `qsnn inspect` read as it is",
    "nir": "a NIR graph, which `qsnn import-nir` reads",
    "zip": "a zip archive, as a torch checkpoint is, which `qsnn convert` reads",
}
"""what :func:`model_file_kind` finds, worded for an error about a file passed to the wrong reader"""
MAX_FILE_BYTES = 256 * 1024 * 1024
"""Cap on the file size."""
MAX_ELEMENTS_PER_DATASET = 16 * 1024 * 1024
"""Cap on elements in one dataset (a 4096 x 4096 weight matrix)."""
MAX_TOTAL_ELEMENTS = 64 * 1024 * 1024
"""Cap on elements in all datasets together."""
MAX_DATASET_DIMS = 2
"""Cap on dataset rank."""
MAX_OBJECTS = 10_000
"""Cap on links in the file."""
MAX_ATTRIBUTES_PER_OBJECT = 256
"""Cap on attributes of one group or dataset."""
MAX_ATTRIBUTE_ELEMENTS = 65_536
"""Cap on elements in one attribute."""
MAX_DEPTH = 16
"""Cap on group nesting depth."""
MAX_DATASET_BYTES = 16 * 1024 * 1024
"""Cap on the decompressed bytes of one dataset (elements x element size)."""
MAX_TOTAL_BYTES = 64 * 1024 * 1024
"""Cap on the decompressed bytes of all datasets and fixed-size attributes together."""
MAX_CHUNKS_PER_DATASET = 4096
"""Cap on the chunks one chunked dataset is split into (from its shape and chunk shape)."""
MAX_TOTAL_CHUNKS = 16_384
"""Cap on the chunks of all datasets together."""
MAX_CHUNK_BYTES = MAX_DATASET_BYTES
"""Cap on the decompressed bytes of one chunk (HDF5 inflates a whole chunk to read any of it)."""
MAX_TOTAL_ATTRIBUTES = 4096
"""Cap on attributes in the whole file."""
MAX_ATTRIBUTE_BYTES = 1024 * 1024
"""Cap on the bytes of one fixed-size attribute value (elements x element size)."""
MAX_STRING_BYTES = 64 * 1024
"""Cap on one string attribute value, checked as it is decoded (variable-length strings have no size in
the metadata; their heap is bounded by the isolated reader's memory budget)."""
MAX_JSON_BYTES = 256 * 1024
"""Cap on a JSON-encoded attribute (``/provenance@tuning_json``)."""
MAX_JSON_DEPTH = 16
"""Cap on the nesting depth of arrays and objects in a JSON attribute."""
ALLOWED_FILTERS = {
    h5py.h5z.FILTER_DEFLATE: "gzip",
    h5py.h5z.FILTER_SHUFFLE: "shuffle",
    h5py.h5z.FILTER_FLETCHER32: "fletcher32",
}
"""HDF5 filter id -> name of the only filters a dataset may use."""
_NUMERIC_KINDS = set("biuf")


@dataclass(frozen=True)
class ReadLimits:
    """The caps one scan applies; the defaults are the .qsnn safe-reading profile."""

    max_objects: int = MAX_OBJECTS
    max_depth: int = MAX_DEPTH
    max_dataset_dims: int = MAX_DATASET_DIMS
    max_elements_per_dataset: int = MAX_ELEMENTS_PER_DATASET
    max_total_elements: int = MAX_TOTAL_ELEMENTS
    max_dataset_bytes: int = MAX_DATASET_BYTES
    max_total_bytes: int = MAX_TOTAL_BYTES
    max_chunks_per_dataset: int = MAX_CHUNKS_PER_DATASET
    max_total_chunks: int = MAX_TOTAL_CHUNKS
    max_chunk_bytes: int = MAX_CHUNK_BYTES
    max_attributes_per_object: int = MAX_ATTRIBUTES_PER_OBJECT
    max_total_attributes: int = MAX_TOTAL_ATTRIBUTES
    max_attribute_elements: int = MAX_ATTRIBUTE_ELEMENTS
    max_attribute_bytes: int = MAX_ATTRIBUTE_BYTES


def default_limits() -> ReadLimits:
    """The .qsnn profile's caps, from this module's constants as they are now."""
    g = globals()
    return ReadLimits(**{name: g[name.upper()] for name in ReadLimits.__dataclass_fields__})


@dataclass
class _Tally:
    """Running totals of one scan."""

    elements: int = 0
    bytes: int = 0
    chunks: int = 0
    attributes: int = 0


def _plain_numeric(dtype: np.dtype) -> bool:
    return (dtype.kind in _NUMERIC_KINDS and dtype.fields is None and dtype.subdtype is None
            and h5py.check_vlen_dtype(dtype) is None and h5py.check_enum_dtype(dtype) in (None, {"FALSE": 0, "TRUE": 1}))


def _count(shape: tuple[int, ...] | None) -> int:
    return int(math.prod(shape)) if shape else 1


def _check_chunks(dcpl, shape: tuple[int, ...], itemsize: int, path: str, limits: ReadLimits,
                  tally: _Tally, issues: list[FormatIssue]) -> bool:
    """Chunk count and chunk size from the chunk shape (metadata only); False when refused."""
    if dcpl.get_layout() != h5py.h5d.CHUNKED:
        return True
    chunk = dcpl.get_chunk()
    n_chunks = math.prod(-(-int(n) // max(int(c), 1)) for n, c in zip(shape, chunk)) if shape else 1
    chunk_bytes = math.prod(int(c) for c in chunk) * itemsize
    tally.chunks += n_chunks
    if n_chunks > limits.max_chunks_per_dataset or chunk_bytes > limits.max_chunk_bytes:
        issues.append(FormatIssue("QSNN-E028", path, f"chunk shape {tuple(chunk)} splits shape {shape} into "
                                  f"{n_chunks} chunks of {chunk_bytes} bytes (caps: <= {limits.max_chunks_per_dataset}"
                                  f" chunks, <= {limits.max_chunk_bytes} bytes each)",
                                  "write the dataset contiguous, or with larger chunks"))
        return False
    if tally.chunks > limits.max_total_chunks:
        issues.append(FormatIssue("QSNN-E028", path, f"more than {limits.max_total_chunks} chunks in the file",
                                  "write the datasets contiguous, or with larger chunks"))
        return False
    return True


def _check_dataset(ds: h5py.Dataset, path: str, issues: list[FormatIssue],
                   limits: ReadLimits | None = None, tally: _Tally | None = None) -> int:
    """Check one dataset's metadata; return its element count (0 when refused)."""
    tally = tally if tally is not None else _Tally()
    limits = limits or default_limits()
    dcpl = ds.id.get_create_plist()
    if dcpl.get_layout() == h5py.h5d.VIRTUAL:
        issues.append(FormatIssue("QSNN-E008", path, "virtual dataset",
                                  "store the data inside the file as a plain dataset"))
        return 0
    if dcpl.get_external_count() > 0:
        issues.append(FormatIssue("QSNN-E007", path, "dataset data is stored in an external file",
                                  "store the data inside the file"))
        return 0
    refused = False
    for i in range(dcpl.get_nfilters()):
        fid = dcpl.get_filter(i)[0]
        if fid not in ALLOWED_FILTERS:
            refused = True
            issues.append(FormatIssue("QSNN-E010", path, f"HDF5 filter id {fid} is not in the whitelist "
                                      f"({', '.join(ALLOWED_FILTERS.values())})",
                                      "write without compression, or with gzip/shuffle only"))
    if refused:
        return 0
    dtype = ds.dtype
    if not _plain_numeric(dtype):
        issues.append(FormatIssue("QSNN-E009", path, f"dtype {dtype} is not a plain numeric type",
                                  "store numeric arrays as int8/float32 as the spec says"))
        return 0
    shape = ds.shape
    if shape is None:  # null dataspace
        issues.append(FormatIssue("QSNN-E021", path, "dataset has a null dataspace",
                                  "store a scalar or an array"))
        return 0
    n = _count(shape)
    if len(shape) > limits.max_dataset_dims or n > limits.max_elements_per_dataset:
        issues.append(FormatIssue("QSNN-E011", path, f"shape {shape} exceeds the reader's caps "
                                  f"(<= {limits.max_dataset_dims} dims, <= {limits.max_elements_per_dataset} "
                                  "elements)", "split or shrink the layer"))
        return 0
    nbytes = n * dtype.itemsize
    if nbytes > limits.max_dataset_bytes:
        issues.append(FormatIssue("QSNN-E027", path, f"{nbytes} bytes once decompressed (shape {shape}, {dtype}), "
                                  f"over the cap of {limits.max_dataset_bytes} per dataset",
                                  "store weights as int8 and parameters as float32; shrink the item"))
        return 0
    if not _check_chunks(dcpl, shape, dtype.itemsize, path, limits, tally, issues):
        return 0
    tally.bytes += nbytes
    tally.elements += n
    return n


def _check_attributes(obj: h5py.HLObject, path: str, issues: list[FormatIssue],
                      limits: ReadLimits | None = None, tally: _Tally | None = None) -> None:
    """Attributes must be numeric, boolean or strings, at most 1-D and small."""
    tally = tally if tally is not None else _Tally()
    limits = limits or default_limits()
    n_attrs = h5py.h5a.get_num_attrs(obj.id)
    if n_attrs > limits.max_attributes_per_object:
        issues.append(FormatIssue("QSNN-E011", path, f"{n_attrs} attributes, over the cap of "
                                  f"{limits.max_attributes_per_object}", "keep metadata small"))
        return
    tally.attributes += n_attrs
    if tally.attributes > limits.max_total_attributes:
        issues.append(FormatIssue("QSNN-E029", path, f"more than {limits.max_total_attributes} attributes in the "
                                  "file", "keep metadata small: a .qsnn file holds about a hundred attributes"))
        return
    for name in obj.attrs:
        where = f"{path if path == '/' else path}@{name}"
        aid = obj.attrs.get_id(name)
        dtype = aid.dtype
        if h5py.check_string_dtype(dtype) is None and not _plain_numeric(dtype):
            issues.append(FormatIssue("QSNN-E009", where, f"attribute dtype {dtype} is not numeric, "
                                      "boolean or string", "store metadata as numbers or UTF-8 strings"))
            continue
        shape = aid.shape if aid.shape is not None else ()  # a null dataspace holds nothing
        n = _count(shape)
        if len(shape) > 1 or n > limits.max_attribute_elements:
            issues.append(FormatIssue("QSNN-E011", where, f"attribute shape {shape} exceeds the caps "
                                      f"(<= 1 dim, <= {limits.max_attribute_elements} elements)",
                                      "store large data as a dataset"))
            continue
        nbytes = n * dtype.itemsize  # a variable-length string counts its reference here, its text when read
        if nbytes > limits.max_attribute_bytes:
            issues.append(FormatIssue("QSNN-E030", where, f"attribute holds {nbytes} bytes, over the cap of "
                                      f"{limits.max_attribute_bytes}", "store large data as a dataset"))
            continue
        tally.bytes += nbytes


def scan_container(f: h5py.File, limits: ReadLimits | None = None) -> list[FormatIssue]:
    """Return every container-level problem of an open file (empty list when safe).

    Reads metadata only; every cap of ``limits`` (default: :func:`default_limits`) is checked before any
    data is read.
    """
    limits = limits or default_limits()
    issues: list[FormatIssue] = []
    tally = _Tally()
    count = 0
    _check_attributes(f, "/", issues, limits, tally)
    stack: list[tuple[h5py.Group, str, int]] = [(f, "", 0)]
    seen: set[tuple[int, int]] = {(h5py.h5o.get_info(f.id).fileno, h5py.h5o.get_info(f.id).addr)}
    while stack:
        group, gpath, depth = stack.pop()
        if len(group) + count > limits.max_objects:
            issues.append(FormatIssue("QSNN-E011", gpath or "/", f"more than {limits.max_objects} objects",
                                      "a .qsnn file holds a few dozen objects"))
            return issues
        for name in group:
            count += 1
            path = f"{gpath}/{name}"
            link = group.get(name, getlink=True)
            if isinstance(link, h5py.ExternalLink):
                issues.append(FormatIssue("QSNN-E005", path, f"external link to {link.filename}:{link.path}",
                                          "copy the target data into the file"))
                continue
            if isinstance(link, h5py.SoftLink):
                issues.append(FormatIssue("QSNN-E006", path, f"soft link to {link.path}",
                                          "store the item itself, not a link"))
                continue
            if not isinstance(link, h5py.HardLink):
                issues.append(FormatIssue("QSNN-E006", path, f"unsupported link type {type(link).__name__}",
                                          "store the item itself, not a link"))
                continue
            obj = group.get(name)
            if obj is None:
                issues.append(FormatIssue("QSNN-E006", path, "link cannot be resolved",
                                          "remove the dangling link"))
                continue
            if isinstance(obj, h5py.Group):
                info = h5py.h5o.get_info(obj.id)
                key = (info.fileno, info.addr)
                if key in seen:
                    issues.append(FormatIssue("QSNN-E006", path, "group reached twice (hard-link alias or cycle)",
                                              "store each group once"))
                    continue
                seen.add(key)
                if depth + 1 > limits.max_depth:
                    issues.append(FormatIssue("QSNN-E011", path, f"groups nested deeper than {limits.max_depth}",
                                              "flatten the group structure"))
                    continue
                _check_attributes(obj, path, issues, limits, tally)
                stack.append((obj, path, depth + 1))
            elif isinstance(obj, h5py.Dataset):
                _check_attributes(obj, path, issues, limits, tally)
                _check_dataset(obj, path, issues, limits, tally)
            else:
                issues.append(FormatIssue("QSNN-E009", path, f"unsupported HDF5 object type {type(obj).__name__}",
                                          "store only groups and numeric datasets"))
            if len(issues) > 100:  # every problem of a sane file fits; a hostile one gets no more time
                return issues
    if tally.elements > limits.max_total_elements:
        issues.append(FormatIssue("QSNN-E011", "/", f"{tally.elements} elements in all exceeds "
                                  f"{limits.max_total_elements}", "the model is too large for this reader"))
    if tally.bytes > limits.max_total_bytes:
        issues.append(FormatIssue("QSNN-E027", "/", f"{tally.bytes} bytes of data in all once decompressed, over "
                                  f"the cap of {limits.max_total_bytes}", "the model is too large for this reader"))
    return issues


def check_string(value: str | bytes, where: str, limit: int = MAX_STRING_BYTES) -> FormatIssue | None:
    """QSNN-E030 when a decoded string attribute is over ``limit`` bytes."""
    if len(value) > limit:
        return FormatIssue("QSNN-E030", where, f"string of {len(value)} bytes, over the cap of {limit}",
                           "keep text attributes short")
    return None


def json_nesting_depth(text: str, stop_at: int = MAX_JSON_DEPTH) -> int:
    """Deepest bracket nesting of JSON ``text`` (strings skipped); stops counting past ``stop_at``."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > stop_at:
                    return deepest
        elif ch in "]}":
            depth -= 1
    return deepest


def check_json_text(text: str, where: str, max_bytes: int = MAX_JSON_BYTES,
                    max_depth: int = MAX_JSON_DEPTH) -> FormatIssue | None:
    """QSNN-E030 when JSON ``text`` is over the size or nesting cap (checked before parsing)."""
    if len(text) > max_bytes:
        return FormatIssue("QSNN-E030", where, f"JSON text of {len(text)} characters, over the cap of {max_bytes}",
                           "keep the JSON metadata short")
    if json_nesting_depth(text, max_depth) > max_depth:
        return FormatIssue("QSNN-E030", where, f"JSON nested deeper than {max_depth} levels",
                           "store flat JSON records")
    return None


def is_nir_layout(f: h5py.File) -> bool:
    """Whether an open HDF5 file has ``nir.write``'s layout at the root (hard links /node and /version) and
    no qsnn_format_version. Only those two links are looked at, without following them."""
    if "qsnn_format_version" in f.attrs:
        return False
    return all(isinstance(f.get(name, getlink=True), h5py.HardLink) for name in ("node", "version"))


def model_file_kind(path: str | os.PathLike[str]) -> str | None:
    """Which of the SDK's model files ``path`` is (a key of :data:`MODEL_FILE_KINDS`), from its first bytes
    and, for HDF5, one root attribute and two root links (nothing followed, no data read); None for any
    other file, or one that cannot be opened."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(HDF5_SIGNATURE))
        if head.startswith(ZIP_SIGNATURE):
            return "zip"
        if head != HDF5_SIGNATURE:
            return None
        with h5py.File(path, "r", locking=False) as f:
            if "qsnn_format_version" in f.attrs:
                return "qsnn"
            return "nir" if is_nir_layout(f) else None
    except (OSError, ValueError):
        return None
