"""SpiNNaker2 backend: unavailable here with the install hint; end to end on the py-spinnaker2 double."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import time
from pathlib import Path

import fake_spinnaker2
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import random_model

from dsqn_sdk.backend import BackendError, BackendUnavailable, UnsupportedModel
from dsqn_sdk.cli.main import cli
from dsqn_sdk.conformance import run_conformance
from dsqn_sdk.energy import spinnaker2_model_energy
from dsqn_sdk.format import read_qsnn, write_qsnn
from dsqn_sdk.models import shipped_model_path
from dsqn_sdk.registry import get_backend, list_backends
from dsqn_sdk.runner import run_model
from dsqn_sdk.tuning import plan_tuning, tune_thresholds, with_threshold_scale

REAL_PACKAGE = importlib.util.find_spec("spinnaker2") is not None
HINT = ("py-spinnaker2 is not installed; it is not on PyPI: "
        "pip install spinnaker2@git+https://gitlab.com/spinnaker2/py-spinnaker2.git")
CONFORMANCE = Path(__file__).resolve().parents[1] / "spec" / "conformance"
S2_CASES = sorted(p.stem for p in CONFORMANCE.glob("*.qsnn")
                  if p.stem.startswith("s2_") or p.stem == "cartpole_spinnaker2")


@pytest.fixture
def fake(monkeypatch):
    pkg = fake_spinnaker2.install(monkeypatch)
    yield pkg
    fake_spinnaker2.release_hangs()


def s2_model(**kw):
    kw.setdefault("timing_mode", "spinnaker2")
    return random_model(**kw)


def backend(**kw):
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    return SpiNNaker2Backend(**kw)


def emulator():
    from dsqn_backends.emulator import EmulatorBackend

    return EmulatorBackend()


def random_rasters(model, batch, seed=0, rate=0.4):
    rng = np.random.default_rng(seed)
    return (rng.random((batch, model.T_sim, model.input_size)) < rate).astype(np.float32)


def assert_same_batch(a, b):
    np.testing.assert_array_equal(a.output, b.output)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert [list(c.spikes_per_layer) for c in a.counts] == [list(c.spikes_per_layer) for c in b.counts]
    assert [c.synaptic_events for c in a.counts] == [c.synaptic_events for c in b.counts]
    if a.spikes is not None or b.spikes is not None:
        assert all(np.array_equal(x, y) for x, y in zip(a.spikes, b.spikes))


def episode_rewards(report):
    return [(e.index, e.reward, e.steps) for e in report.episodes]


# ------------------------------------------------------------------ availability and conformance
@pytest.mark.skipif(REAL_PACKAGE, reason="py-spinnaker2 is installed here")
def test_unavailable_without_py_spinnaker2_with_the_install_hint():
    from dsqn_backends.spinnaker2 import SpiNNaker2Backend

    assert SpiNNaker2Backend.availability() == (False, HINT)
    info = {i.name: i for i in list_backends()}["spinnaker2"]
    assert not info.available and info.reason == HINT
    with pytest.raises(BackendUnavailable, match="py-spinnaker2 is not installed"):
        get_backend("spinnaker2")
    with pytest.raises(BackendUnavailable, match="py-spinnaker2 is not installed"):
        SpiNNaker2Backend().prepare(s2_model())


def test_passes_the_spinnaker2_conformance_cases_on_the_double(fake):
    report = run_conformance(backend())
    ran = [r for r in report.results if r.status != "skip"]
    assert report.passed and report.tolerance_class == "float_tol"
    assert {r.name for r in ran} >= {"s2_subtract_scalar", "s2_zero", "s2_threshold_equality", "s2_deep_hops",
                                     "cartpole_spinnaker2", "s2_per_neuron_threshold_bias"}
    skipped = {r.name: r.detail for r in report.results if r.status == "skip"}
    assert "timing mode 'snntorch'" in skipped["snn_zero"]
    assert "generator 'current'" in skipped["s2_current_input"]


@pytest.mark.parametrize("case", [c for c in S2_CASES if c != "s2_current_input"])
def test_batched_equals_unbatched_equals_the_emulator_bit_for_bit(fake, case):
    model = read_qsnn(CONFORMANCE / f"{case}.qsnn")
    rasters = random_rasters(model, 40, seed=len(case))
    batched, one_by_one, em = backend(), backend(max_copies=1), emulator()
    for be in (batched, one_by_one, em):
        be.prepare(model)
    a = batched.infer_batch(rasters, record=("spikes",))
    b = one_by_one.infer_batch(rasters, record=("spikes",))
    c = em.infer_batch(rasters, record=("spikes",))
    assert_same_batch(a, b)
    assert_same_batch(a, c)
    limit = batched.batch_limit(model)
    assert batched.run_summary()["runs"] == math.ceil(40 / limit) and one_by_one.run_summary()["runs"] == 40
    single = batched.infer(rasters[3], record=("spikes", "output_trace"))
    np.testing.assert_array_equal(single.output, c.output[3])
    np.testing.assert_array_equal(single.output_trace[-1], single.output)


# ------------------------------------------------------------------ network mapping
def test_network_mapping_follows_the_documented_api(fake):
    from dsqn_backends.spinnaker2 import NON_SPIKING_THRESHOLD

    rng = np.random.default_rng(1)
    bias = [rng.uniform(-2, 2, 16).astype(np.float32), None, np.array([0.5, -0.5], np.float32)]
    model = s2_model(biases=bias, resets=["subtract", "zero", "none"], T_sim=7)
    be = backend()
    be.prepare(model)
    chip = be._network(3, False, 4)   # three copies ask for a network of four (a power of two)
    net = chip.net
    assert chip.copies == 4
    models = [p.neuron_model for p in net.populations]
    assert models == ["spike_list", "lif_no_delay", "lif_no_delay", "lif_no_delay"]
    assert [p.size for p in net.populations] == [4 * 8, 4 * 16, 4 * 16, 4 * 2]
    h1, h2, out = net.populations[1:]
    assert h1.params["reset"] == "reset_by_subtraction" and h2.params["reset"] == "reset_to_v_reset"
    np.testing.assert_array_equal(h1.params["i_offset"], np.tile(bias[0], 4))
    np.testing.assert_array_equal(h2.params["i_offset"], np.zeros(64, np.float32))
    np.testing.assert_array_equal(h1.params["alpha_decay"], np.full(64, 0.8, np.float32))
    assert np.all(out.params["threshold"] == NON_SPIKING_THRESHOLD) and out.record == ["v_last"]
    assert be._network(1, True, 1).layers[-1].record == ["v"]
    # the PEs the backend counts are the PEs of the per-core limits it sets on the populations
    from dsqn_backends.spinnaker2 import chip_layout

    assert [p.max_atoms_per_core for p in net.populations] == [100, 250, 250, 250]
    assert chip_layout(model, 250).pes(4) == sum(math.ceil(p.size / p.max_atoms_per_core) for p in net.populations)
    traced = be._network(1, True, 1).net.populations
    assert traced[-1].max_atoms_per_core == 16
    assert chip_layout(model, 250, trace=True).pes(1) == sum(math.ceil(p.size / p.max_atoms_per_core)
                                                             for p in traced)
    for proj, layer in zip(net.projections, model.layers):
        n_out, n_in = layer.weight.shape
        w = np.zeros((4 * n_out, 4 * n_in), dtype=np.int64)
        for i, j, weight, delay in proj.connections:
            assert isinstance(weight, int) and weight != 0 and delay == 0
            w[j, i] = weight
        # block diagonal: copy c's neurons talk only to copy c's neurons, with the model's weights
        expected = np.zeros_like(w)
        for c in range(4):
            expected[c * n_out:(c + 1) * n_out, c * n_in:(c + 1) * n_in] = layer.weight
        np.testing.assert_array_equal(w, expected)


def test_runs_t_sim_plus_one_tick_per_hop_and_spike_lists_equal_rasters(fake):
    model = s2_model(sizes=(6, 10, 10, 10, 3), thresholds=[50.3, 49.7, 50.3], T_sim=5)
    be = backend()
    be.prepare(model)
    raster = (np.random.default_rng(2).random((5, 6)) < 0.5).astype(np.float32)
    a = be.infer(raster, record=("spikes", "output_trace"))
    b = be.infer({i: np.flatnonzero(raster[:, i]).tolist() for i in range(6)}, record=("spikes", "output_trace"))
    assert a.output_trace.shape == (5 + 4, 3)
    assert all(s.shape[0] == 9 for s in a.spikes)
    np.testing.assert_array_equal(a.output, b.output)
    assert all(np.array_equal(x, y) for x, y in zip(a.spikes, b.spikes))
    # a spike of hidden layer 3 can first reach the readout at tick 4 (input t=0 -> h1 t=1 -> h2 t=2 -> h3 t=3)
    assert np.all(a.output_trace[:4] == 0)
    assert fake_spinnaker2.Brian2Backend.runs == 2


def test_energy_is_modelled_per_inference_plus_an_unavailable_measurement(fake):
    model = s2_model(T_sim=10)
    be = backend(max_copies=4)
    be.prepare(model)
    res = be.infer({0: [0, 3, 5], 3: [1, 2]}, record=())
    ticks = 10 + 3
    assert res.spikes is None and res.output_trace is None
    assert res.counts.spikes_per_layer[0] == 5 and res.counts.neuron_updates == (16 + 16 + 2) * ticks
    expected = spinnaker2_model_energy(res.counts.synaptic_events, res.counts.neuron_updates, ticks * 1e-3)
    assert res.energy[0].value == expected[0].value
    assert res.energy[1].value == pytest.approx(0.334 * (0.010 + 10 * 1e-3))  # paper: host 10 ms + T_sim x tick
    assert res.energy[2].kind == "unavailable" and res.energy[2].value is None
    assert res.latency_s > 0
    batch = be.infer_batch(random_rasters(model, 10))     # 10 items, 4 copies per run: 3 runs
    events = sum(c.synaptic_events for c in batch.counts)
    updates = sum(c.neuron_updates for c in batch.counts)
    # chip time of 10 inferences one after another: the figures of the same items run one by one
    assert [e.value for e in batch.energy[:2]] == [e.value for e in spinnaker2_model_energy(
        events, updates, 10 * ticks * 1e-3, sim_time_s=10 * 10 * 1e-3, inferences=10)]
    assert batch.energy[1].value == pytest.approx(10 * 0.334 * (0.010 + 10 * 1e-3))
    summary = be.run_summary()
    assert summary["runs"] == 4 and summary["copies_per_run"] == 4
    assert summary["chip_s_per_run"] == pytest.approx(ticks * 1e-3) and summary["host_s_total"] > 0


def test_the_simulator_is_created_once_per_prepare_and_a_chip_once_per_run(fake):
    sim = backend()
    sim.prepare(s2_model())
    for _ in range(3):
        sim.infer({0: [1]})
    assert fake_spinnaker2.Brian2Backend.created == 1 and fake_spinnaker2.Brian2Backend.runs == 3
    hw = backend(eth_ip="192.168.1.2")
    hw.prepare(s2_model())
    hw.infer({0: [1]})
    hw.infer_batch(random_rasters(s2_model(), 5))
    assert fake_spinnaker2.SpiNNaker2Chip.created == 2 == fake_spinnaker2.SpiNNaker2Chip.runs
    in_thread = backend(eth_ip="192.168.1.2", run_timeout_s=None)   # no worker thread, no limit
    in_thread.prepare(s2_model())
    assert in_thread.infer({0: [1]}).output.tolist() == hw.infer({0: [1]}).output.tolist()
    assert fake_spinnaker2.SpiNNaker2Chip.runs == 4


def test_each_copy_runs_with_its_own_thresholds(fake):
    model = read_qsnn(shipped_model_path("cartpole-s2"))
    scales = [0.6, 1.0, 1.4, 0.8, 1.2]
    variants = [with_threshold_scale(model, 1, s) for s in scales]
    rasters = random_rasters(model, len(scales), seed=4, rate=0.5)
    thresholds = [np.stack([np.broadcast_to(v.layers[k].threshold, (64,)) for v in variants]) for k in (0, 1)]
    for make in (backend, emulator):   # the SpiNNaker2 copies and the base class's regrouping
        be = make()
        be.prepare(model)
        got = be.infer_variants(rasters, thresholds, record=("spikes",))
        for b, v in enumerate(variants):
            ref = emulator()
            ref.prepare(v)
            want = ref.infer(rasters[b], record=("spikes",))
            np.testing.assert_array_equal(got.output[b], want.output)
            assert all(np.array_equal(s[b], w) for s, w in zip(got.spikes, want.spikes))
        assert len(set(map(tuple, got.output.tolist()))) > 1   # the thresholds made a difference
    assert be.infer(rasters[0]).output.tolist() == emulator_output(model, rasters[0])  # prepared model restored


def emulator_output(model, raster):
    em = emulator()
    em.prepare(model)
    return em.infer(raster).output.tolist()


# ------------------------------------------------------------------ closed loop and tuning run counts
def test_32_cartpole_episodes_in_lock_step_take_at_most_200_chip_runs(fake):
    be = backend()
    report = run_model("cartpole-s2", be, episodes=32, num_envs=32)
    runs = fake_spinnaker2.runs()
    assert runs <= 200 and report.backend_runs["runs"] == runs
    assert runs == max(e.steps for e in report.episodes)   # one run per control step of all 32 envs
    em = run_model("cartpole-s2", "emulator", episodes=32, num_envs=32)
    assert episode_rewards(report) == episode_rewards(em)
    unbatched = run_model("cartpole-s2", backend(max_copies=1), episodes=3)
    assert episode_rewards(unbatched) == episode_rewards(em)[:3]


@pytest.mark.parametrize("name", ["acrobot-s2", "acrobot-ft-s2"])
def test_acrobot_s2_runs_the_same_on_the_double_batched_unbatched_and_on_the_emulator(fake, name):
    batched = run_model(name, backend(), episodes=6, num_envs=6)
    em = run_model(name, "emulator", episodes=6, num_envs=6)
    one = run_model(name, backend(max_copies=1), episodes=1)
    assert episode_rewards(batched) == episode_rewards(em)
    assert episode_rewards(one) == episode_rewards(em)[:1]


def _sweeps(records):
    return [r.model_dump(exclude={"created_utc"}) | {"backend": None} for r in records]


def test_the_default_cartpole_tune_takes_at_most_1000_runs_and_equals_the_emulator(fake):
    model = read_qsnn(shipped_model_path("cartpole-s2"))
    tuned, records = tune_thresholds(model, backend())
    runs = fake_spinnaker2.runs()
    assert runs <= 1000
    plan = plan_tuning(model, backend())
    assert runs <= plan.runs <= 1000 and plan.estimated_s <= 3600
    tuned_em, records_em = tune_thresholds(model, "emulator")
    assert _sweeps(records) == _sweeps(records_em)
    assert [np.asarray(la.threshold).tolist() for la in tuned.layers] == \
        [np.asarray(la.threshold).tolist() for la in tuned_em.layers]


def test_qsnn_tune_on_the_engine_takes_the_library_tunes_chip_runs_and_makes_its_records(fake, tmp_path):
    out = tmp_path / "tuned.qsnn"
    res = CliRunner().invoke(cli, ["tune", "cartpole-s2", "--backend", "spinnaker2", "-o", str(out)])
    assert res.exit_code == 0, res.output
    cli_runs = fake_spinnaker2.runs()
    model = read_qsnn(shipped_model_path("cartpole-s2"))
    library, records = tune_thresholds(model, backend())
    print(f"chip runs: qsnn tune {cli_runs}, tune_thresholds {fake_spinnaker2.runs() - cli_runs}")
    assert cli_runs == fake_spinnaker2.runs() - cli_runs <= plan_tuning(model, backend()).runs <= 1000
    tuned = read_qsnn(out)
    written = tuned.metadata.provenance.tuning
    assert written[:-len(records)] == model.metadata.provenance.tuning  # the input's history, then this tune
    assert [r.model_dump(exclude={"created_utc"}) for r in written[-len(records):]] == \
        [r.model_dump(exclude={"created_utc"}) for r in records]
    assert [la.threshold.tolist() for la in tuned.layers] == [la.threshold.tolist() for la in library.layers]
    _, on_emulator = tune_thresholds(model, "emulator")
    assert _sweeps(written[-len(records):]) == _sweeps(on_emulator)


def test_a_tune_batched_equals_the_unbatched_tune_and_the_per_candidate_runs(fake):
    model = read_qsnn(shipped_model_path("acrobot-s2"))
    kw = dict(layers=[1], scales=[0.7, 1.3], episodes=2, seed=3)
    _, batched = tune_thresholds(model, backend(), **kw)
    runs_batched = fake_spinnaker2.runs()
    _, unbatched = tune_thresholds(model, backend(max_copies=1), **kw)
    assert _sweeps(batched) == _sweeps(unbatched)
    assert fake_spinnaker2.runs() - runs_batched > 3 * runs_batched   # six items per step, one run vs six
    # the first sweep, candidate by candidate through the ordinary closed loop
    means = [run_model(with_threshold_scale(model, 1, s), "emulator", episodes=2, seed=3).summary.mean_reward
             for s in batched[0].values]
    assert batched[0].results == means


# ------------------------------------------------------------------ limits and bad input
@pytest.mark.parametrize("kw, message", [
    (dict(timing_mode="snntorch"), r"timing mode 'snntorch' not supported.*qsnn convert CHECKPOINT.pt "
                                   r"--target spinnaker2"),
    (dict(generator="current"), "generator 'current' not supported"),
    (dict(sizes=(8, 40_000, 2), thresholds=[60.0]), r"one copy needs \d+ processing elements .*one chip has 148"),
    (dict(resets=["none", "subtract", "none"]), "reset 'none' on a spiking layer"),
    (dict(tick_s=5e-5), r"tick 5e-05 s is shorter than the 0.0001 s"),
])
def test_rejects_what_the_chip_cannot_run_before_running(fake, kw, message):
    with pytest.raises(UnsupportedModel, match=message):
        backend().prepare(s2_model(**kw))
    assert fake_spinnaker2.runs() == 0


def test_a_too_short_tick_override_is_refused_in_check(fake):
    assert any("shorter than" in p for p in backend(sys_tick_in_s=1e-5).check(s2_model()))
    assert backend(sys_tick_in_s=2e-3).check(s2_model()) == []


def test_weights_of_minus_128_are_refused_naming_layer_count_and_converter_option(fake):
    model = s2_model()
    model.layers[1].weight[:3, 0] = -128
    with pytest.raises(UnsupportedModel, match=r"layer 1: 3 weights outside \[-127, 127\].*--target spinnaker2"):
        backend().prepare(model)


def test_long_runs_record_only_the_final_readout_potential(fake):
    model = s2_model(sizes=(4, 6, 2), thresholds=[40.0], T_sim=1200)   # 1202 ticks: too long for "v"
    be = backend()
    be.prepare(model)
    rasters = random_rasters(model, 2, rate=0.05)
    res = be.infer_batch(rasters)
    em = emulator()
    em.prepare(model)
    np.testing.assert_array_equal(res.output, em.infer_batch(rasters).output)
    with pytest.raises(BackendError, match="caps a run at 941 ticks; this model runs 1202"):
        be.infer(rasters[0], record=("output_trace",))


def test_py_spinnaker2_errors_are_wrapped(fake, monkeypatch):
    with pytest.raises(BackendError, match=r"py-spinnaker2 network construction failed: ValueError: max atoms"):
        backend(max_atoms_per_core=1000, max_copies=1).prepare(s2_model())
    be = backend()
    be.prepare(s2_model())

    def broken(self, net, timesteps, **kw):
        raise OSError("board firmware mismatch")
    monkeypatch.setattr(fake_spinnaker2.Brian2Backend, "run", broken)
    with pytest.raises(BackendError, match="spinnaker2 run on the simulator failed: OSError: board firmware"):
        be.infer({0: [1]})


def test_an_unreachable_chip_fails_in_bounded_time_and_refuses_further_runs(fake):
    fake_spinnaker2.UNREACHABLE.add("10.9.9.9")
    be = backend(eth_ip="10.9.9.9", run_timeout_s=0.3)
    be.prepare(s2_model())
    t0 = time.perf_counter()
    with pytest.raises(BackendError, match=r"chip at 10.9.9.9 did not finish within 0.3 s"):
        be.infer({0: [1]})
    assert time.perf_counter() - t0 < 5
    with pytest.raises(BackendError, match="an earlier run was abandoned"):
        be.infer({0: [1]})


def test_bad_options_are_refused_at_construction(fake):
    with pytest.raises(BackendError, match="not an IP address"):
        backend(eth_ip="chip.local:17893", simulator=False)
    with pytest.raises(BackendError, match="max_copies must be >= 1"):
        backend(max_copies=0)


def test_bad_spike_lists_are_rejected_before_the_run(fake):
    from dsqn_sdk.spikes import SpikeInputError

    be = backend()
    be.prepare(s2_model())
    with pytest.raises(SpikeInputError, match="out of range"):
        be.infer({99: [1]})
    with pytest.raises(SpikeInputError, match="outside the window"):
        be.infer({0: [10]})
    with pytest.raises(SpikeInputError, match="other than 0 and 1"):
        be.infer_batch(np.full((2, 10, 8), 0.5, np.float32))
    assert fake_spinnaker2.runs() == 0


# ------------------------------------------------------------------ CLI
def test_qsnn_run_cartpole_s2_on_the_double(fake):
    res = CliRunner().invoke(cli, ["run", "cartpole-s2", "--backend", "spinnaker2", "--episodes", "4",
                                   "--num-envs", "4", "--backend-opt", "max_copies=2"])
    assert res.exit_code == 0, res.output
    assert "reward 200.00" in res.output
    assert "spinnaker2 runs: " in res.output and "2 network copies per run" in res.output
    assert "chip time per run 13 ms (ticks x tick)" in res.output
    doc = json.loads(CliRunner().invoke(cli, ["run", "cartpole-s2", "--backend", "spinnaker2", "--episodes", "1",
                                              "--json"]).output)
    assert doc["backend_runs"]["runs"] == doc["summary"]["total_steps"]


def test_an_unreachable_chip_from_the_cli_writes_nothing(fake, tmp_path):
    fake_spinnaker2.UNREACHABLE.add("10.9.9.8")
    opts = ["--backend", "spinnaker2", "--backend-opt", "eth_ip=10.9.9.8", "--backend-opt", "run_timeout_s=0.3"]
    res = CliRunner().invoke(cli, ["run", "cartpole-s2", *opts, "--episodes", "1", "--record",
                                   str(tmp_path / "traces.h5")])
    assert res.exit_code == 1 and "did not finish within 0.3 s" in res.output
    assert "Traceback" not in res.output
    res = CliRunner().invoke(cli, ["tune", "cartpole-s2", *opts, "-o", str(tmp_path / "tuned.qsnn")])
    assert res.exit_code == 1 and "did not finish within 0.3 s" in res.output
    assert list(tmp_path.iterdir()) == []


def test_tune_dry_run_counts_runs_without_running(fake, tmp_path):
    res = CliRunner().invoke(cli, ["tune", "cartpole-s2", "--backend", "spinnaker2", "--dry-run", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["runs"] == 2 * 200 and doc["estimated_s"] == 3 * 400 <= 3600
    assert fake_spinnaker2.runs() == 0
    res = CliRunner().invoke(cli, ["tune", "cartpole-s2", "--backend", "spinnaker2", "--dry-run",
                                   "--backend-opt", "max_copies=1", "--seconds-per-run", "2"])
    assert res.exit_code == 0 and "at most 22,000 runs" in res.output and "about 12.22 h" in res.output
    res = CliRunner().invoke(cli, ["tune", "cartpole-s2"])
    assert res.exit_code == 2 and "--output" in res.output


@pytest.mark.parametrize("args, message", [
    (["--backend-opt", "no_such=1"], "backend 'spinnaker2' has no option 'no_such'"),
    (["--backend-opt", "eth_ip"], "expected KEY=VALUE"),
    (["--backend-opt", "max_copies=1", "--backend-opt", "max_copies=2"], "given twice"),
    (["--backend-opt", "max_copies=0"], "spinnaker2 backend: max_copies must be >= 1, got 0"),
    (["--backend-opt", "max_copies=many"], "option max_copies='many': Input should be a valid integer"),
    (["--backend-opt", "run_timeout_s=soon"], "option run_timeout_s='soon': Input should be a valid number"),
    (["--backend-opt", "eth_ip=chip.local", "--backend-opt", "simulator=false"], "is not an IP address"),
])
def test_bad_backend_options_are_usage_errors(fake, args, message):
    for command in (["run", "cartpole-s2", "--episodes", "1"], ["conformance"]):
        res = CliRunner().invoke(cli, [*command, "--backend", "spinnaker2", *args])
        assert res.exit_code == 2 and message in res.output, res.output


def test_conformance_takes_backend_options_and_backends_lists_them(fake):
    res = CliRunner().invoke(cli, ["conformance", "--backend", "spinnaker2", "--backend-opt", "max_copies=1",
                                   "--include", "s2_zero"])
    assert res.exit_code == 0 and "PASS" in res.output
    res = CliRunner().invoke(cli, ["backends", "--verbose"])
    assert res.exit_code == 0
    assert "eth_ip: str | None = None" in res.output and "max_copies: int | None = None" in res.output
    doc = json.loads(CliRunner().invoke(cli, ["backends", "--verbose", "--json"]).output)
    assert "run_timeout_s: float | None = 120.0" in {d["name"]: d for d in doc}["spinnaker2"]["options"]


def test_parse_backend_options_types():
    from dsqn_sdk.cli.params import parse_backend_options

    assert parse_backend_options(("eth_ip=192.168.1.2", "simulator=true", "max_copies=8", "sys_tick_in_s=2e-3",
                                  "engine=numpy", "x=none")) == {
        "eth_ip": "192.168.1.2", "simulator": True, "max_copies": 8, "sys_tick_in_s": 0.002, "engine": "numpy",
        "x": None}


# ------------------------------------------------------------------ converter and shipped models
def test_convert_warns_about_minus_128_and_target_spinnaker2_clips(fake, tmp_path):
    src = shipped_model_path("cartpole").with_name("cartpole-pretrained.pt")
    plain, target = tmp_path / "l3.qsnn", tmp_path / "l3-s2.qsnn"
    res = CliRunner().invoke(cli, ["convert", str(src), "--lambda", "3", "--timing", "spinnaker2", "-o", str(plain),
                                   "--check-observations", "0"])
    assert res.exit_code == 0, res.output
    weights = [la.weight for la in read_qsnn(plain).layers]
    for k, name in enumerate(["fcs.0", "fcs.1", "fcs.2"]):
        n = int(np.count_nonzero(weights[k] == -128))
        if n:
            assert f"layer {name}: {n} weights of -128" in res.output and "--target spinnaker2" in res.output
    assert sum(int(np.count_nonzero(w == -128)) for w in weights) > 0
    with pytest.raises(UnsupportedModel, match="weights outside"):
        backend().prepare(read_qsnn(plain))
    res = CliRunner().invoke(cli, ["convert", str(src), "--lambda", "3", "--target", "spinnaker2", "-o", str(target),
                                   "--check-observations", "0"])
    assert res.exit_code == 0 and "weights of -128" not in res.output
    model = read_qsnn(target)
    assert model.metadata.timing.mode == "spinnaker2" and model.metadata.quantization.clip_min == -127
    clipped = [np.where(w == -128, -127, w) for w in weights]
    assert all(np.array_equal(a.weight, b) for a, b in zip(model.layers, clipped))
    backend().prepare(model)
    res = CliRunner().invoke(cli, ["convert", str(src), "--target", "spinnaker2", "--timing", "snntorch", "-o",
                                   str(tmp_path / "x.qsnn")])
    assert res.exit_code == 2 and not (tmp_path / "x.qsnn").exists()


@pytest.mark.parametrize("name, source", [("cartpole-s2", "cartpole"), ("acrobot-s2", "acrobot")])
def test_shipped_spinnaker2_models_come_from_the_shipped_checkpoints(fake, name, source):
    model = read_qsnn(shipped_model_path(name))
    ref = read_qsnn(shipped_model_path(source))
    assert model.metadata.timing.mode == "spinnaker2" and model.metadata.provenance.source_file == f"{source}.pt"
    assert [la.weight.shape for la in model.layers] == [la.weight.shape for la in ref.layers]
    assert min(int(la.weight.min()) for la in model.layers) >= -127
    assert [r.parameter for r in model.metadata.provenance.tuning] == ["threshold_scale.0", "threshold_scale.1"]
    assert backend().check(model) == []


def test_a_spinnaker2_model_written_and_read_back_runs_the_same(fake, tmp_path):
    model = read_qsnn(shipped_model_path("cartpole-s2"))
    write_qsnn(dataclasses.replace(model), tmp_path / "m.qsnn")
    a = run_model(tmp_path / "m.qsnn", backend(), episodes=2, num_envs=2)
    b = run_model("cartpole-s2", "emulator", episodes=2, num_envs=2)
    assert episode_rewards(a) == episode_rewards(b)


def test_a_backend_without_batching_tunes_the_same_through_the_default_infer_variants():
    from dsqn_backends.emulator import EmulatorBackend

    class OneAtATime(EmulatorBackend):
        name = "one-at-a-time"

        @property
        def capabilities(self):
            return dataclasses.replace(super().capabilities, batch=False)

        def infer_batch(self, rasters, *, record=()):
            return super(EmulatorBackend, self).infer_batch(rasters, record=record)   # the base class's loop

    model = read_qsnn(shipped_model_path("acrobot-s2"))
    kw = dict(layers=[0], scales=[0.6, 1.4], episodes=2, seed=5)
    _, plain = tune_thresholds(model, OneAtATime(), **kw)
    _, batched = tune_thresholds(model, "emulator", **kw)
    assert _sweeps(plain) == _sweeps(batched) and len(set(plain[0].results)) > 1
    plan = plan_tuning(model, OneAtATime(), layers=[0], scales=[0.6, 1.4], episodes=2)
    assert plan.copies_per_run == 1 and plan.runs_per_step == 6 and plan.runs == 500 * 6
