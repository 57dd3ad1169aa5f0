"""Container safety scan: refuse hostile HDF5 features before any data is read.

The scan walks every link with ``getlink=True`` (it never follows one) and
inspects metadata only: link kinds, dataset dtype, shape, storage layout and
filters, attribute dtype and shape. It reads no dataset or attribute values.
The caps and the filter whitelist are part of the spec ("Safe-reading profile").
"""

from __future__ import annotations

import h5py
import numpy as np

from .errors import FormatIssue

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
"""A .qsnn file starts with the HDF5 signature at byte 0 (no user block)."""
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
ALLOWED_FILTERS = {
    h5py.h5z.FILTER_DEFLATE: "gzip",
    h5py.h5z.FILTER_SHUFFLE: "shuffle",
    h5py.h5z.FILTER_FLETCHER32: "fletcher32",
}
"""HDF5 filter id -> name of the only filters a dataset may use."""
_NUMERIC_KINDS = set("biuf")


def _plain_numeric(dtype: np.dtype) -> bool:
    return (dtype.kind in _NUMERIC_KINDS and dtype.fields is None and dtype.subdtype is None
            and h5py.check_vlen_dtype(dtype) is None and h5py.check_enum_dtype(dtype) in (None, {"FALSE": 0, "TRUE": 1}))


def _check_dataset(ds: h5py.Dataset, path: str, issues: list[FormatIssue]) -> int:
    """Check one dataset's metadata; return its element count (0 when refused)."""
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
    n = int(np.prod(shape, dtype=np.float64)) if shape else 1
    if len(shape) > MAX_DATASET_DIMS or n > MAX_ELEMENTS_PER_DATASET:
        issues.append(FormatIssue("QSNN-E011", path, f"shape {shape} exceeds the reader's caps "
                                  f"(<= {MAX_DATASET_DIMS} dims, <= {MAX_ELEMENTS_PER_DATASET} elements)",
                                  "split or shrink the layer"))
        return 0
    return n


def _check_attributes(obj: h5py.HLObject, path: str, issues: list[FormatIssue]) -> None:
    """Attributes must be numeric, boolean or strings, at most 1-D and small."""
    names = list(obj.attrs)
    if len(names) > MAX_ATTRIBUTES_PER_OBJECT:
        issues.append(FormatIssue("QSNN-E011", path, f"{len(names)} attributes, over the cap of "
                                  f"{MAX_ATTRIBUTES_PER_OBJECT}", "keep metadata small"))
        return
    for name in names:
        where = f"{path if path == '/' else path}@{name}"
        aid = obj.attrs.get_id(name)
        dtype = aid.dtype
        if h5py.check_string_dtype(dtype) is None and not _plain_numeric(dtype):
            issues.append(FormatIssue("QSNN-E009", where, f"attribute dtype {dtype} is not numeric, "
                                      "boolean or string", "store metadata as numbers or UTF-8 strings"))
            continue
        shape = aid.shape
        n = int(np.prod(shape, dtype=np.float64)) if shape else 1
        if len(shape) > 1 or n > MAX_ATTRIBUTE_ELEMENTS:
            issues.append(FormatIssue("QSNN-E011", where, f"attribute shape {shape} exceeds the caps "
                                      f"(<= 1 dim, <= {MAX_ATTRIBUTE_ELEMENTS} elements)",
                                      "store large data as a dataset"))


def scan_container(f: h5py.File) -> list[FormatIssue]:
    """Return every container-level problem of an open file (empty list when safe)."""
    issues: list[FormatIssue] = []
    total = 0
    count = 0
    _check_attributes(f, "/", issues)
    stack: list[tuple[h5py.Group, str, int]] = [(f, "", 0)]
    seen: set[tuple[int, int]] = {(h5py.h5o.get_info(f.id).fileno, h5py.h5o.get_info(f.id).addr)}
    while stack:
        group, gpath, depth = stack.pop()
        for name in group:
            count += 1
            if count > MAX_OBJECTS:
                issues.append(FormatIssue("QSNN-E011", gpath or "/", f"more than {MAX_OBJECTS} objects",
                                          "a .qsnn file holds a few dozen objects"))
                return issues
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
                if depth + 1 > MAX_DEPTH:
                    issues.append(FormatIssue("QSNN-E011", path, f"groups nested deeper than {MAX_DEPTH}",
                                              "flatten the group structure"))
                    continue
                _check_attributes(obj, path, issues)
                stack.append((obj, path, depth + 1))
            elif isinstance(obj, h5py.Dataset):
                _check_attributes(obj, path, issues)
                total += _check_dataset(obj, path, issues)
            else:
                issues.append(FormatIssue("QSNN-E009", path, f"unsupported HDF5 object type {type(obj).__name__}",
                                          "store only groups and numeric datasets"))
    if total > MAX_TOTAL_ELEMENTS:
        issues.append(FormatIssue("QSNN-E011", "/", f"{total} elements in all exceeds {MAX_TOTAL_ELEMENTS}",
                                  "the model is too large for this reader"))
    return issues
