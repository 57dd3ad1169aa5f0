"""Trace files: streamed, atomic, readable back; a failed run leaves no half-written file."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_model

from dsqn_sdk.backend import BackendError
from dsqn_sdk.runner import read_traces, run_model
from dsqn_sdk.runner.traces import TRACE_FORMAT


class Boom(BackendError):
    pass


def test_vector_and_single_records_hold_the_same_episodes(tmp_path):
    model = random_model(generator="poisson", seed=8)
    run_model(model, "emulator", episodes=5, seed=2, record=tmp_path / "single.h5")
    run_model(model, "emulator", episodes=5, seed=2, num_envs=3, record=tmp_path / "vec.h5")
    a, b = read_traces(tmp_path / "single.h5"), read_traces(tmp_path / "vec.h5")
    assert [e.index for e in a.episodes] == [e.index for e in b.episodes] == list(range(5))
    for x, y in zip(a.episodes, b.episodes):
        assert x.action == y.action and x.reward == y.reward
        for sx, sy in zip(x.stacked_spikes(), y.stacked_spikes()):
            np.testing.assert_array_equal(sx, sy)
    assert a.attrs["trace_format"] == TRACE_FORMAT and a.attrs["n_episodes"] == 5


def test_read_traces_can_select_episodes(tmp_path):
    run_model(random_model(seed=1), "emulator", episodes=4, record=tmp_path / "t.h5")
    sel = read_traces(tmp_path / "t.h5", episodes={1, 3})
    assert [e.index for e in sel.episodes] == [1, 3]
    assert all(len(e.spikes) == e.steps == len(e.output_trace) for e in sel.episodes)


def test_a_run_that_fails_midway_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "t.h5"
    target.write_bytes(b"previous contents")
    from dsqn_sdk.registry import get_backend
    backend = get_backend("emulator")
    calls = {"n": 0}
    real_infer = backend.infer

    def failing_infer(spikes, *, record=()):
        calls["n"] += 1
        if calls["n"] > 30:
            raise Boom("device lost")
        return real_infer(spikes, record=record)

    monkeypatch.setattr(backend, "infer", failing_infer)
    with pytest.raises(Boom):
        run_model(random_model(seed=1), backend, episodes=5, record=target)
    assert target.read_bytes() == b"previous contents"
    assert [p.name for p in tmp_path.iterdir()] == ["t.h5"]


def test_not_a_trace_file_is_refused(tmp_path):
    import h5py
    with h5py.File(tmp_path / "x.h5", "w") as f:
        f.attrs["something"] = 1
    with pytest.raises(ValueError, match="not a dsqn-trace file"):
        read_traces(tmp_path / "x.h5")
