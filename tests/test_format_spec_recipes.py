"""The spec's recipes, re-implemented from the text, agree with the code (hash, encoding, quantisation)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import h5py
import numpy as np
import pytest

from dsqn_sdk.encoding import Encoder
from dsqn_sdk.format import content_sha256, read_qsnn

FIXTURES = Path(__file__).parent / "fixtures" / "v1.0" / "valid"


@pytest.mark.parametrize("name", ["cartpole_scalar_threshold.qsnn", "acrobot_per_neuron_bias.qsnn"])
def test_content_hash_recipe_from_the_spec(name):
    """Section 'Content hash', computed straight from the HDF5 datasets."""
    h = hashlib.sha256()
    with h5py.File(FIXTURES / name, "r") as f:
        n = len(f["network/layers"])
        items = [f"network/layers/{k}/{d}" for k in range(n) for d in ("weight", "threshold", "beta", "bias")
                 if d in f[f"network/layers/{k}"]] + ["encoding/feature_scale"]
        for item in items:
            a = f[item][()]
            dtype = {"i": "|i1", "f": "<f4"}[a.dtype.kind]
            a = np.asarray(a).reshape(-1) if np.ndim(a) == 0 else a  # a scalar counts as shape [1]
            shape = "[" + ", ".join(str(d) for d in a.shape) + "]"
            h.update(f"{item}|{dtype}|{shape}|".encode("ascii"))
            h.update(np.ascontiguousarray(a).astype(dtype).tobytes())
        stored = f.attrs["content_sha256"]
    assert h.hexdigest() == stored == content_sha256(read_qsnn(FIXTURES / name))


def test_hash_does_not_depend_on_byte_order_or_compression(tmp_path):
    src = FIXTURES / "cartpole_scalar_threshold.qsnn"
    path = tmp_path / "be.qsnn"
    path.write_bytes(src.read_bytes())
    with h5py.File(path, "a") as f:
        w = f["network/layers/0/threshold"][()]
        del f["network/layers/0/threshold"]
        f.create_dataset("network/layers/0/threshold", data=w.astype(">f4"))
        w = f["network/layers/1/weight"][()]
        del f["network/layers/1/weight"]
        f.create_dataset("network/layers/1/weight", data=w, compression="gzip")
    read_qsnn(path)  # verifies the stored hash


def _spec_raster(obs, feature_scale, clip_max, generator, T, key):
    """Section 'Encoding', steps 1-5, written from the text."""
    y = np.asarray(obs, np.float64) / np.asarray(feature_scale, np.float64)
    c = np.empty(2 * y.size)
    c[0::2], c[1::2] = np.maximum(y, 0), np.maximum(-y, 0)
    p = np.minimum(np.maximum(c, 0), clip_max)
    if generator == "poisson":
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(list(key))))
        return (rng.random((T, p.size)) < p).astype(np.float32)
    if generator == "regular":
        t = np.arange(T)[:, None]
        return (np.floor((t + 1) * p) > np.floor(t * p)).astype(np.float32)
    return np.tile(p.astype(np.float32), (T, 1))


@pytest.mark.parametrize("generator", ["poisson", "regular", "current"])
def test_encoding_section_matches_the_encoder(generator):
    enc = Encoder(generator=generator, feature_scale=np.array([2.0, 0.5, 1.0]), clip_max=0.8, T_sim=16)
    obs = np.array([1.3, -0.2, -7.0])
    for key in [(0, 0, 0), (7, 3, 11)]:
        want = _spec_raster(obs, enc.feature_scale, 0.8, generator, 16, key)
        assert np.array_equal(enc.raster(obs, *key), want)


def test_regular_code_spike_counts_are_floor_T_p():
    enc = Encoder(generator="regular", feature_scale=np.ones(2), clip_max=1.0, T_sim=10)
    r = enc.raster(np.array([0.5, -0.35]))
    assert r.sum(axis=0).tolist() == [5, 0, 0, 3]
    assert np.flatnonzero(r[:, 0]).tolist() == [1, 3, 5, 7, 9]


@pytest.mark.parametrize("rounding,expected", [("nearest", [2, 4, -2, 0, 127, -128]),
                                               ("floor", [2, 3, -3, -1, 127, -128])])
def test_converter_follows_the_quantization_section(rounding, expected):
    """w_q = clip(R(w*scale), -128, 127); R = floor or round-half-to-even; fractions as the spec defines."""
    quantize = pytest.importorskip("dsqn_converters.quantize")
    w = np.array([1.25, 1.75, -1.25, -0.25, 100.0, -150.0])
    q, clipped, zero = quantize.quantize_matrix(w, 2.0, rounding)
    assert q.dtype == np.int8 and q.tolist() == expected
    assert clipped == pytest.approx(2 / 6)
    assert zero == pytest.approx(float(np.mean(np.array(expected) == 0)))
