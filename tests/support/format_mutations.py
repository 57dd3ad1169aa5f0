"""Mutations of a .qsnn file for fuzzing readers (used by tests/test_format_fuzz.py and scripts/fuzz_format.py;
test support code, not part of the installed format core).

Each mutation edits a file in place, driven by a ``random.Random`` so a case
is reproducible from its seed. Structured mutations (attributes, datasets,
items, hostile HDF5 features) go through h5py; byte mutations (flips,
truncation) act on the raw bytes. The reader under test must answer every
mutated file with a model or a :class:`~dsqn_sdk.format.QSNNFormatError`.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any, Callable

import h5py
import numpy as np

STRUCTURED = ("set_attr", "del_attr", "del_item", "replace_dataset", "add_hostile", "rename_item", "add_bomb")
BOMBS = ("gzip_fill", "confetti", "huge_chunk", "many_datasets", "many_attrs_total", "json_records", "deep_json",
         "long_string", "wide_string_attr")
"""Resource bombs: small on disk, huge (or slow) when read without the byte/chunk/attribute/JSON budgets."""
BYTES = ("flip_bytes", "truncate")
KINDS = STRUCTURED + BYTES

_KNOWN_ATTRS = (
    "qsnn_format_version", "producer_name", "content_sha256", "op", "op_version", "spiking", "reset",
    "threshold_domain", "lambda", "scale", "max_mode", "rounding", "clip_min", "clip_max", "max_abs_weight",
    "clipped_fraction", "zero_fraction", "T_sim", "tick_s", "mode", "reset_delay", "generator", "scheme",
    "seed_rule", "rule", "tie", "env_id", "observation_size", "n_actions", "action_labels", "control_interval_s",
    "tuning_json", "source_sha256",
)
_STR = h5py.string_dtype("utf-8")


def _attr_values(rng: random.Random) -> Any:
    pool: list[Callable[[], Any]] = [
        lambda: np.int64(rng.choice([0, -1, 1, 2, 3, 8, 2**31, 2**62, -(2**40)])),
        lambda: np.float64(rng.choice([0.0, -1.0, 0.5, 1.5, 1e-300, 1e300, float("nan"), float("inf")])),
        lambda: rng.choice(["", "x", "1.0", "1.7", "2.0", "0.1", "snntorch", "spinnaker2", "subtract", "none",
                            "lif", "per-layer", "global", "nearest", "poisson", "current", "[]", "null",
                            '[{"parameter": "t"}]', "\u00e9\u2603", "a" * 5000]),
        lambda: np.bool_(rng.random() < 0.5),
        lambda: np.asarray([rng.uniform(-2, 2) for _ in range(rng.randint(0, 4))], dtype=np.float64),
        lambda: np.asarray(["a", "b", "c"][: rng.randint(1, 3)], dtype=_STR),
        lambda: np.int8(rng.randint(-128, 127)),
        lambda: np.float32(rng.uniform(-5, 5)),
        lambda: np.bytes_(b"\xff\xfe bytes"),
        lambda: h5py.Empty("f4"),
        lambda: np.zeros((2, 2)),
    ]
    return rng.choice(pool)()


def _objects(f: h5py.File) -> tuple[list[str], list[str]]:
    """(group paths, dataset paths) reachable by hard links, without following any other link."""
    groups, datasets = ["/"], []
    stack = ["/"]
    seen = {h5py.h5o.get_info(f.id).addr}
    while stack and len(groups) + len(datasets) < 2000:
        g = stack.pop()
        for name in f[g]:
            p = f"{g.rstrip('/')}/{name}"
            link = f[g].get(name, getlink=True)
            if not isinstance(link, h5py.HardLink):
                continue
            obj = f[g].get(name)
            if isinstance(obj, h5py.Group):
                addr = h5py.h5o.get_info(obj.id).addr
                if addr in seen:  # an alias or cycle: do not walk it twice
                    continue
                seen.add(addr)
                groups.append(p)
                stack.append(p)
            elif isinstance(obj, h5py.Dataset):
                datasets.append(p)
    return groups, datasets


def _new_array(a: np.ndarray, rng: random.Random) -> np.ndarray:
    ops: list[Callable[[], np.ndarray]] = [
        lambda: a.astype(rng.choice(["i1", "i2", "u1", "f2", "f4", "f8", "?", "c8", ">f4", ">i1", "i8"])),
        lambda: a.reshape(-1),
        lambda: a.reshape(a.shape + (1,)),
        lambda: a.T,
        lambda: a.reshape(-1)[: max(0, a.size - 1)],
        lambda: np.zeros((0,), a.dtype),
        lambda: np.asarray(a.reshape(-1)[0] if a.size else 0, a.dtype),
        lambda: np.full(a.shape, rng.choice([np.nan, np.inf, -np.inf, 0, -1, 1e30]), dtype=np.float32),
        lambda: np.concatenate([a.reshape(-1), a.reshape(-1)]),
        lambda: np.asarray(["1", "2"], dtype=_STR),
        lambda: np.zeros(2, dtype=[("a", "f4"), ("b", "i1")]),
        lambda: np.full(a.shape, rng.randint(-128, 127), dtype=np.int8),
    ]
    return rng.choice(ops)()


def _hostile(f: h5py.File, groups: list[str], datasets: list[str], rng: random.Random) -> str:
    g = f[rng.choice(groups)]
    name = f"fz{rng.randint(0, 999)}"
    kind = rng.choice(["soft", "external", "lzf", "virtual", "external_storage", "datatype", "alias", "deep",
                       "huge", "many_attrs"])
    if kind == "soft":
        g[name] = h5py.SoftLink(rng.choice(groups + datasets + ["/nowhere"]))
    elif kind == "external":
        g[name] = h5py.ExternalLink("elsewhere.h5", "/x")
    elif kind == "lzf":
        g.create_dataset(name, data=np.arange(16, dtype="i1"), compression="lzf")
    elif kind == "virtual":
        layout = h5py.VirtualLayout(shape=(4,), dtype="f4")
        layout[:] = h5py.VirtualSource("elsewhere.h5", "x", shape=(4,))
        g.create_virtual_dataset(name, layout, fillvalue=0)
    elif kind == "external_storage":
        g.create_dataset(name, shape=(4,), dtype="f4", external=[("elsewhere.bin", 0, 16)])
    elif kind == "datatype":
        g[name] = np.dtype("f4")
    elif kind == "alias":
        g[name] = f[rng.choice(groups)]
    elif kind == "deep":
        g.create_group("/".join(["d"] * 20))
    elif kind == "huge":
        g.create_dataset(name, shape=rng.choice([(5000, 5000), (2, 2, 2), (1, 1, 1, 1)]), dtype="i1", chunks=True)
    else:
        for i in range(300):
            g.attrs[f"a{i}"] = i
    return f"add_hostile {kind} at {g.name}/{name}"


def _bomb(f: h5py.File, groups: list[str], rng: random.Random) -> str:
    g = f[rng.choice(groups)]
    name = f"bz{rng.randint(0, 999)}"
    kind = rng.choice(BOMBS)
    if kind == "gzip_fill":  # declared, never written: HDF5 builds every byte from the fill value on read
        side = rng.choice([2048, 4096])
        g.create_dataset(name, shape=(side, side), dtype=rng.choice(["f8", "i4", "i1"]), chunks=(side // 4, side // 4),
                         compression="gzip", fillvalue=1)
    elif kind == "confetti":
        g.create_dataset(name, shape=(rng.choice([100_000, 1_000_000]),), dtype="i1", chunks=(1,), fillvalue=1)
    elif kind == "huge_chunk":
        g.create_dataset(name, shape=(1,), maxshape=(None,), dtype="f8", chunks=(rng.choice([1 << 22, 1 << 24]),))
    elif kind == "many_datasets":
        sub = g.create_group(name)
        for i in range(rng.choice([100, 300])):
            sub.create_dataset(f"d{i}", shape=(256, 256), dtype="f8", chunks=(256, 256), fillvalue=1.0,
                               compression="gzip")
    elif kind == "many_attrs_total":
        for k in range(rng.choice([17, 20])):
            sub = f.require_group(f"{name}_{k}")
            for i in range(250):
                sub.attrs[f"a{i}"] = i
    elif kind == "json_records":
        text = "[" + ",".join(['{"parameter":"x","values":[1],"results":[1]}'] * rng.choice([10_000, 100_000])) + "]"
        f.require_group("provenance").attrs["tuning_json"] = text
    elif kind == "deep_json":
        depth = rng.choice([64, 10_000, 100_000])
        f.require_group("provenance").attrs["tuning_json"] = "[" * depth + "]" * depth
    elif kind == "long_string":
        g.attrs[name] = "x" * rng.choice([100_000, 2_000_000])
    else:
        g.attrs[name] = np.array([b"y" * 2_000_000], dtype="S2000000")
    return f"add_bomb {kind} at {g.name}/{name}"


def _structured(f: h5py.File, kind: str, rng: random.Random) -> str:
    groups, datasets = _objects(f)
    if kind == "add_bomb":
        return _bomb(f, groups, rng)
    if kind == "set_attr":
        obj = f[rng.choice(groups + datasets)]
        keys = list(obj.attrs)
        key = rng.choice(keys) if keys and rng.random() < 0.7 else rng.choice(_KNOWN_ATTRS)
        obj.attrs[key] = _attr_values(rng)
        return f"set_attr {obj.name}@{key}"
    if kind == "del_attr":
        candidates = [(p, k) for p in groups + datasets for k in f[p].attrs]
        if not candidates:
            return "del_attr (none)"
        p, k = rng.choice(candidates)
        del f[p].attrs[k]
        return f"del_attr {p}@{k}"
    if kind == "del_item":
        items = [p for p in groups + datasets if p != "/"]
        p = rng.choice(items)
        del f[p]
        return f"del_item {p}"
    if kind == "replace_dataset":
        small = [d for d in datasets if f[d].size is not None and f[d].size <= 100_000]
        if not small:
            return "replace_dataset (none small enough)"
        p = rng.choice(small)
        a = np.asarray(f[p][()])
        new = _new_array(a, rng)
        del f[p]
        f.create_dataset(p, data=new)
        return f"replace_dataset {p} -> {new.dtype} {new.shape}"
    if kind == "rename_item":
        items = [p for p in groups + datasets if p != "/"]
        p = rng.choice(items)
        parent = p.rsplit("/", 1)[0] or "/"
        new = rng.choice(["0", "1", "2", "9", "x", "weight", "threshold", "layers", "timing", "01"])
        target = f"{parent.rstrip('/')}/{new}"
        if target in f:
            return f"rename_item {p} (target exists)"
        f.move(p, target)
        return f"rename_item {p} -> {target}"
    return _hostile(f, groups, datasets, rng)


def mutate(path: str | Path, kinds: list[str], rng: random.Random) -> list[str]:
    """Apply ``kinds`` in order (structured before byte mutations); return what was done.

    A structured mutation that h5py cannot perform on this file is skipped
    (the mutator is not under test).
    """
    path = Path(path)
    done: list[str] = []
    structured = [k for k in kinds if k in STRUCTURED]
    byte_level = [k for k in kinds if k in BYTES]
    if structured:
        try:
            with h5py.File(path, "a") as f:
                for kind in structured:
                    try:
                        done.append(_structured(f, kind, rng))
                    except Exception as exc:  # noqa: BLE001 - the mutator is allowed to fail
                        done.append(f"{kind} skipped ({type(exc).__name__})")
        except OSError as exc:
            done.append(f"structured skipped ({type(exc).__name__})")
    for kind in byte_level:
        data = bytearray(path.read_bytes())
        if not data:
            continue
        if kind == "flip_bytes":
            n = rng.randint(1, 8)
            for _ in range(n):
                data[rng.randrange(len(data))] ^= rng.randint(1, 255)
            done.append(f"flip_bytes x{n}")
        else:
            cut = rng.randrange(len(data))
            data = data[:cut]
            done.append(f"truncate to {cut}")
        path.write_bytes(bytes(data))
    return done
