"""Container safety scan: refuse hostile HDF5 features before any data is read.

The scan walks every link with ``getlink=True`` (it never follows one) and
inspects dataset metadata only: dtype, shape, storage layout and filters.
"""

from __future__ import annotations

import h5py
import numpy as np

from .errors import FormatIssue

MAX_ELEMENTS_PER_DATASET = 16 * 1024 * 1024
"""Cap on elements in one dataset (a 4096 x 4096 weight matrix)."""
MAX_TOTAL_ELEMENTS = 64 * 1024 * 1024
"""Cap on elements in all datasets together."""
MAX_OBJECTS = 10_000
"""Cap on links in the file."""
ALLOWED_FILTERS = {
    h5py.h5z.FILTER_DEFLATE,   # gzip
    h5py.h5z.FILTER_SHUFFLE,
    h5py.h5z.FILTER_FLETCHER32,
}
_NUMERIC_KINDS = set("biuf")


def _check_dataset(ds: h5py.Dataset, path: str, issues: list[FormatIssue]) -> int:
    dcpl = ds.id.get_create_plist()
    if dcpl.get_layout() == h5py.h5d.VIRTUAL:
        issues.append(FormatIssue("QSNN-E008", path, "virtual dataset",
                                  "store the data inside the file as a plain dataset"))
        return 0
    if dcpl.get_external_count() > 0:
        issues.append(FormatIssue("QSNN-E007", path, "dataset data is stored in an external file",
                                  "store the data inside the file"))
        return 0
    for i in range(dcpl.get_nfilters()):
        fid = dcpl.get_filter(i)[0]
        if fid not in ALLOWED_FILTERS:
            issues.append(FormatIssue("QSNN-E010", path, f"HDF5 filter id {fid} is not allowed",
                                      "write without compression, or with gzip/shuffle only"))
    dtype = ds.dtype
    if dtype.kind not in _NUMERIC_KINDS or dtype.fields is not None or dtype.subdtype is not None \
            or h5py.check_vlen_dtype(dtype) is not None:
        issues.append(FormatIssue("QSNN-E009", path, f"dtype {dtype} is not a plain numeric type",
                                  "store numeric arrays as int8/float32 as the spec says"))
        return 0
    shape = ds.shape
    if shape is None:  # null dataspace
        issues.append(FormatIssue("QSNN-E021", path, "dataset has a null dataspace",
                                  "store a scalar or an array"))
        return 0
    n = int(np.prod(shape, dtype=np.int64)) if shape else 1
    if len(shape) > 2 or n > MAX_ELEMENTS_PER_DATASET:
        issues.append(FormatIssue("QSNN-E011", path, f"shape {shape} exceeds the reader's caps "
                                  f"(<= 2 dims, <= {MAX_ELEMENTS_PER_DATASET} elements)",
                                  "split or shrink the layer"))
        return 0
    return n


def scan_container(f: h5py.File) -> list[FormatIssue]:
    """Return every container-level problem of an open file (empty list when safe)."""
    issues: list[FormatIssue] = []
    total = 0
    count = 0
    stack: list[tuple[h5py.Group, str]] = [(f, "")]
    seen: set[tuple[int, int]] = set()
    while stack:
        group, gpath = stack.pop()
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
            obj = group.get(name)
            if obj is None:
                issues.append(FormatIssue("QSNN-E006", path, "link cannot be resolved",
                                          "remove the dangling link"))
                continue
            key = (obj.id.fileno, obj.id.addr) if hasattr(obj.id, "addr") else None
            if isinstance(obj, h5py.Group):
                if key is not None and key in seen:
                    issues.append(FormatIssue("QSNN-E006", path, "hard link cycle or alias",
                                              "store each group once"))
                    continue
                if key is not None:
                    seen.add(key)
                stack.append((obj, path))
            elif isinstance(obj, h5py.Dataset):
                total += _check_dataset(obj, path, issues)
            else:
                issues.append(FormatIssue("QSNN-E009", path, "unsupported HDF5 object type",
                                          "store only groups and numeric datasets"))
    if total > MAX_TOTAL_ELEMENTS:
        issues.append(FormatIssue("QSNN-E011", "/", f"{total} elements in all exceeds {MAX_TOTAL_ELEMENTS}",
                                  "the model is too large for this reader"))
    return issues
