"""Round trip of the .qsnn writer and reader."""

from __future__ import annotations

import h5py
import numpy as np
from conftest import random_model

from dsqn_sdk.format import read_qsnn, write_qsnn


def test_round_trip_is_lossless(tmp_path):
    model = random_model(biases=[np.linspace(-1, 1, 16), None, np.array([0.5, -0.5])])
    path = write_qsnn(model, tmp_path / "m.qsnn")
    back = read_qsnn(path)
    assert back.metadata == model.metadata
    for a, b in zip(model.layers, back.layers):
        assert a.meta == b.meta
        for name in ("weight", "threshold", "beta", "bias"):
            x, y = getattr(a, name), getattr(b, name)
            assert (x is None) == (y is None)
            if x is not None:
                assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
    assert back.feature_scale.tobytes() == model.feature_scale.tobytes()


def test_unknown_optional_items_survive_a_rewrite(tmp_path):
    path = write_qsnn(random_model(), tmp_path / "m.qsnn")
    with h5py.File(path, "a") as f:
        f["/timing"].attrs["jitter_s"] = 1e-6
        f.create_group("/calibration").create_dataset("gain", data=np.arange(4, dtype=np.float32))
        f["/calibration"].attrs["board"] = "s2-201"
    model = read_qsnn(path)
    out = write_qsnn(model, tmp_path / "rewritten.qsnn")
    with h5py.File(out, "r") as f:
        assert f["/timing"].attrs["jitter_s"] == 1e-6
        assert f["/calibration/gain"][()].tolist() == [0, 1, 2, 3]
        assert f["/calibration"].attrs["board"] == "s2-201"
