"""The numba and NumPy engines of the emulator agree exactly, and the compiled spike-list path matches the core's."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import random_model

from dsqn_backends.emulator import EmulatorBackend
from dsqn_sdk.format.build import build_model
from dsqn_sdk.spikes import SpikeInputError, spike_lists_to_raster

RECORD = ("spikes", "output_trace")


def random_case(seed, mode, reset, reset_delay, generator):
    """A random model with per-neuron or scalar parameters, biases on some layers, a leaky readout."""
    rng = np.random.default_rng(seed)
    n_hidden = int(rng.integers(1, 4))
    sizes = [int(2 * rng.integers(1, 7))] + [int(rng.integers(3, 40)) for _ in range(n_hidden)] + [
        int(rng.integers(2, 5))]
    weights = [rng.integers(-128, 128, size=(b, a)).astype(np.int8) for a, b in zip(sizes[:-1], sizes[1:])]
    per_neuron = bool(rng.integers(0, 2))
    thresholds = [rng.uniform(20, 200, size=n).astype(np.float32) if per_neuron else np.float32(rng.uniform(20, 200))
                  for n in sizes[1:-1]]
    betas = [rng.uniform(0.3, 1.0, size=n).astype(np.float32) if per_neuron else np.float32(rng.uniform(0.3, 1.0))
             for n in sizes[1:]]
    biases = [rng.normal(0, 10, size=n).astype(np.float32) if rng.integers(0, 2) else None for n in sizes[1:]]
    T = int(rng.integers(1, 25))
    model = build_model(weights, thresholds, env_id="CartPole-v0", feature_scale=[1.0] * (sizes[0] // 2),
                        T_sim=T, betas=betas, biases=biases, resets=[reset] * n_hidden + ["none"],
                        timing_mode=mode, reset_delay=reset_delay, generator=generator)
    rasters = rng.random((5, T, sizes[0])).astype(np.float32)
    if generator == "current":
        rasters[rasters < 0.3] = 0  # some zero inputs, as the encoder gives for the off channel
    else:
        rasters = (rasters < rng.uniform(0.1, 0.9)).astype(np.float32)
    return model, rasters


def assert_matches_numpy_engine(fast, model, rasters):
    """``fast`` (a prepared backend) gives the NumPy engine's recorded batch on ``rasters`` bit for bit:
    readouts, traces, spikes of every layer and counts. Returns (fast's batch, the prepared NumPy engine)."""
    ref = EmulatorBackend(engine="numpy")
    ref.prepare(model)
    a = fast.infer_batch(rasters, record=RECORD)
    b = ref.infer_batch(rasters, record=RECORD)
    np.testing.assert_array_equal(a.output, b.output)
    np.testing.assert_array_equal(a.output_trace, b.output_trace)
    assert len(a.spikes) == len(b.spikes) == len(model.layers)
    for x, y in zip(a.spikes, b.spikes):
        np.testing.assert_array_equal(x, y)
    assert list(a.counts) == list(b.counts)
    return a, ref


CASES = list(itertools.product(["snntorch", "spinnaker2"], ["subtract", "zero", "none"], [True, False],
                               ["poisson", "current"]))


@pytest.mark.parametrize("mode,reset,reset_delay,generator", CASES)
def test_engines_agree_exactly(mode, reset, reset_delay, generator):
    fired = 0
    for seed in range(4):
        model, rasters = random_case(seed, mode, reset, reset_delay, generator)
        fast = EmulatorBackend(engine="numba")
        fast.prepare(model)
        a, ref = assert_matches_numpy_engine(fast, model, rasters)
        one_fast = fast.infer(rasters[0])
        one_ref = ref.infer(rasters[0])
        np.testing.assert_array_equal(one_fast.output, one_ref.output)
        assert one_fast.counts == one_ref.counts
        fired += sum(int(s.sum()) for s in a.spikes[1:])
    assert fired > 0  # the cases exercise spiking, not only silence


@pytest.mark.parametrize("spikes", [
    {0: [3, 1]}, {0: [1, 1]}, {1: [-1]}, {9: [0]}, {0: [2.0]}, {True: [1]}, {0: [True]}, {0: "12"},
    {np.int64(2): [0, 4]}, {0: (1, 5)}, {0: np.array([1, 5])}, {0: [2**70]}, {}, {3: []},
    {0: [0, 1, 2, 3, 4, 5, 6, 7], 7: [7], 2: [0, 7]},
])
def test_compiled_spike_list_path_matches_the_core(spikes):
    model = random_model(generator="poisson")
    n_in, T = model.input_size, model.T_sim
    assert (n_in, T) == (8, 10)
    backend = EmulatorBackend(engine="numba")
    backend.prepare(model)
    try:
        expected = spike_lists_to_raster(spikes, n_in, T)
    except SpikeInputError as exc:
        with pytest.raises(SpikeInputError) as got:
            backend.infer(spikes)
        assert str(got.value) == str(exc)
        return
    np.testing.assert_array_equal(backend.infer(spikes).output, backend.infer(expected).output)
    np.testing.assert_array_equal(backend._raster(spikes), expected)


def test_large_batches_on_threads_equal_single_calls():
    from dsqn_backends.emulator import PARALLEL_MIN_BATCH

    model, _ = random_case(1, "spinnaker2", "subtract", True, "poisson")
    rng = np.random.default_rng(9)
    rasters = (rng.random((PARALLEL_MIN_BATCH + 7, model.T_sim, model.input_size)) < 0.5).astype(np.float32)
    for threads in (1, 2):
        backend = EmulatorBackend(engine="numba", batch_threads=threads)
        backend.prepare(model)
        batch = backend.infer_batch(rasters)
        for b in (0, 1, PARALLEL_MIN_BATCH // 2, PARALLEL_MIN_BATCH + 6):
            one = backend.infer(rasters[b])
            np.testing.assert_array_equal(batch.output[b], one.output)
            assert batch.counts[b] == one.counts


@pytest.mark.parametrize("summation", ["gather", "dense"])
@pytest.mark.parametrize("mode", ["snntorch", "spinnaker2"])
def test_each_forced_summation_path_equals_the_numpy_engine(summation, mode):
    """'auto' picks gather or dense per layer and tick; each path alone must give the same bits."""
    for seed in range(6):
        model, rasters = random_case(seed, mode, "subtract", bool(seed % 2), "poisson")
        forced = EmulatorBackend(engine="numba", summation=summation)
        forced.prepare(model)
        assert_matches_numpy_engine(forced, model, rasters)


def test_batch_one_fast_path_gives_the_recorded_paths_output_action_and_counts():
    model, rasters = random_case(3, "snntorch", "subtract", True, "poisson")
    backend = EmulatorBackend(engine="numba")
    backend.prepare(model)
    silent = np.zeros_like(rasters[0])   # all-zero readout: a tie, which the lowest index must win
    for raster in list(rasters) + [silent]:
        lean = backend.infer(raster)
        full = backend.infer(raster, record=RECORD)
        np.testing.assert_array_equal(lean.output, full.output)
        assert lean.action == full.action == int(np.argmax(full.output))
        assert lean.counts == full.counts
        assert list(lean.energy) == list(full.energy)


def test_an_unknown_summation_path_is_refused():
    with pytest.raises(ValueError, match="unknown summation path 'sparse'"):
        EmulatorBackend(engine="numba", summation="sparse")


def test_a_large_batch_on_one_thread_leaves_the_thread_settings_alone():
    """numba's thread count is process-wide (and shared with torch under the OpenMP layer)."""
    import numba
    import torch

    model, rasters = random_case(2, "snntorch", "subtract", True, "poisson")
    big = np.resize(rasters, (100,) + rasters.shape[1:])
    backend = EmulatorBackend(engine="numba")   # batch_threads=1
    backend.prepare(model)
    torch_before, numba_before = torch.get_num_threads(), numba.get_num_threads()
    torch.set_num_threads(1)
    try:
        backend.infer_batch(big)
        assert torch.get_num_threads() == 1
        assert numba.get_num_threads() == numba_before
    finally:
        torch.set_num_threads(torch_before)


def wide_case(mode):
    """[600, 300, 5]: about 540 of 600 inputs and 290 of 300 hidden neurons active per tick, so both spike-fed
    layers sum more rows than int16 holds (256 rows of int8), with weights at the int8 extremes."""
    rng = np.random.default_rng(11)
    w_hidden = rng.integers(-128, 128, size=(300, 600)).astype(np.int8)
    w_hidden[:, :300] = -128   # the first 300 rows alone sum to -38,400 per neuron
    w_out = rng.integers(-128, 128, size=(5, 300)).astype(np.int8)
    w_out[0] = -128
    w_out[1] = 127
    thresholds = np.where(np.arange(300) < 290, -1e6, rng.uniform(-500, 500, 300)).astype(np.float32)
    model = build_model([w_hidden, w_out], [thresholds], env_id="CartPole-v0", feature_scale=[1.0] * 300, T_sim=4,
                        timing_mode=mode, generator="poisson")
    rasters = (rng.random((3, 4, 600)) < 0.9).astype(np.float32)
    return model, rasters


@pytest.mark.parametrize("summation", ["auto", "gather", "dense"])
@pytest.mark.parametrize("mode", ["snntorch", "spinnaker2"])
def test_layers_summing_more_rows_than_int16_holds_equal_the_numpy_engine(summation, mode):
    model, rasters = wide_case(mode)
    fast, ref = EmulatorBackend(engine="numba", summation=summation), EmulatorBackend(engine="numpy")
    for backend in (fast, ref):
        backend.prepare(model)
    got, want = (backend.infer_batch(rasters, record=RECORD) for backend in (fast, ref))
    assert min(int(s.sum(axis=-1).max()) for s in want.spikes) > 256   # the case does reach the wide sums
    for x, y in [(got.output, want.output), (got.output_trace, want.output_trace), *zip(got.spikes, want.spikes),
                 (fast.infer(rasters[1]).output, want.output[1])]:
        np.testing.assert_array_equal(x, y)
    assert list(got.counts) == list(want.counts)


def wide_layer_case(width, with_bias, mode, seed):
    """[24, width, width, 3] with weights at the int8 extremes in some rows and spike densities from almost
    none to almost all: the hidden layers' int16 sums go column block by column block (64 at a time, then
    the columns left over), or for a second layer of more than 256 KiB of weights in row blocks across all
    columns, from a single row up to the int16 limit (and beyond it in int32 for width 520)."""
    rng = np.random.default_rng(seed)
    sizes = [24, width, width, 3]
    weights = [rng.integers(-128, 128, size=(b, a)).astype(np.int8) for a, b in zip(sizes[:-1], sizes[1:])]
    weights[0] = rng.integers(0, 128, size=(width, 24)).astype(np.int8)   # layer 1 follows the input density
    weights[1][:, : width // 2] = -128   # up to width/2 rows of -128: sums down to -128 * width/2
    thresholds = [rng.uniform(50, 1200, size=width).astype(np.float32),
                  rng.uniform(-2000, 2000, size=width).astype(np.float32)]
    biases = [rng.normal(0, 10, size=n).astype(np.float32) if with_bias else None for n in sizes[1:]]
    model = build_model(weights, thresholds, env_id="CartPole-v0", feature_scale=[1.0] * 12, T_sim=12,
                        biases=biases, timing_mode=mode, generator="poisson")
    density = rng.uniform(0.0, 0.98, size=(40, 1, 1))
    density[:2] = 0.01   # almost silent samples: no row or a single one
    rasters = (rng.random((40, 12, 24)) < density).astype(np.float32)
    return model, rasters


@pytest.mark.parametrize("width", [64, 135, 256, 520])   # 520: more int8 weights than go by column blocks
@pytest.mark.parametrize("with_bias", [False, True])
@pytest.mark.parametrize("mode", ["snntorch", "spinnaker2"])
def test_layers_wider_than_one_column_block_equal_the_numpy_engine(width, with_bias, mode):
    model, rasters = wide_layer_case(width, with_bias, mode, seed=width + 7 * with_bias)
    fast = EmulatorBackend(engine="numba", summation="gather")
    fast.prepare(model)
    got, _ = assert_matches_numpy_engine(fast, model, rasters)
    counts = got.spikes[1].sum(axis=-1)   # hidden layer 1's spikes per tick: the rows layer 2 sums
    assert counts.min() <= 1 and counts.max() >= 0.8 * width   # from one row (or none) to most of them
    for b in (0, 17, 39):
        np.testing.assert_array_equal(fast.infer(rasters[b]).output, got.output[b])


def test_the_left_pack_table_lists_each_bytes_set_bits_in_order():
    from dsqn_backends._emulator_numba_kernels import left_pack_table

    table = left_pack_table().reshape(256, 8)
    assert table.dtype == np.uint8
    np.testing.assert_array_equal(table[0], [0] * 8)
    np.testing.assert_array_equal(table[0b00000001], [0, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(table[0b10000000], [7, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(table[0b10110010], [1, 4, 5, 7, 0, 0, 0, 0])
    np.testing.assert_array_equal(table[0b11111111], [0, 1, 2, 3, 4, 5, 6, 7])


PORTABLE_ACTIVE_LISTS = """
import sys
from llvmlite import binding
features = binding.get_host_cpu_features
def without_avx512():
    found = features()
    for name in list(found):
        if name.startswith("avx512"):
            found[name] = False
    return found
binding.get_host_cpu_features = without_avx512
sys.path.insert(0, sys.argv[1])
import numpy as np
import dsqn_backends._emulator_numba_kernels as kernels
assert not kernels.COMPRESS_STORE
from dsqn_backends.emulator import EmulatorBackend
from test_emulator_engines import CASES, assert_matches_numpy_engine, random_case
for mode, reset, reset_delay, generator in CASES:
    if generator != "poisson":
        continue
    for seed in range(3):
        model, rasters = random_case(seed, mode, reset, reset_delay, generator)
        fast = EmulatorBackend(engine="numba"); fast.prepare(model)
        recorded, ref = assert_matches_numpy_engine(fast, model, rasters)
        np.testing.assert_array_equal(fast.infer_batch(rasters).output, recorded.output)
print("portable active lists agree")
"""


def test_the_portable_active_lists_agree_on_a_cpu_with_avx512(tmp_path):
    """On an AVX-512 CPU every other test runs the compress-store active lists; this one compiles the
    kernels as a CPU without AVX-512 would (in a child process, with its own numba cache) and checks the
    portable path against the NumPy engine."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from dsqn_backends import _emulator_numba_kernels as kernels

    if not kernels.COMPRESS_STORE:
        pytest.skip("this CPU has no AVX-512: every other test already runs the portable active lists")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    done = subprocess.run([sys.executable, "-c", PORTABLE_ACTIVE_LISTS, str(Path(__file__).parent)], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "portable active lists agree" in done.stdout


def test_the_input_current_table_holds_each_spike_patterns_summed_weights():
    from dsqn_backends._emulator_numba_kernels import input_current_table

    w = np.array([[1, -2, 127], [-128, 5, 0]], np.int8)   # 2 neurons, 3 inputs
    table = input_current_table(w, np.zeros(2, np.float32)).reshape(8, 2)
    assert table.dtype == np.float32
    np.testing.assert_array_equal(table[0b000], [0, 0])
    np.testing.assert_array_equal(table[0b001], [1, -128])
    np.testing.assert_array_equal(table[0b010], [-2, 5])
    np.testing.assert_array_equal(table[0b101], [128, -128])
    np.testing.assert_array_equal(table[0b111], [126, -123])
    biased = input_current_table(w, np.array([0.1, -2.5], np.float32)).reshape(8, 2)
    np.testing.assert_array_equal(biased[0b000], np.array([0.1, -2.5], np.float32))
    np.testing.assert_array_equal(biased[0b101], np.float32([128, -128]) + np.float32([0.1, -2.5]))


def model_blob(backend):
    """The numba engine's packed model of a prepared emulator."""
    return backend._run.__self__.model


def every_input_pattern_case(mode, n_in=8, hidden=True, generator="poisson", width=24):
    """A model with ``n_in`` inputs (then a hidden layer of ``width`` neurons, or straight the readout,
    whose potentials then show any error in the first layer's currents), and rasters whose ticks run
    through every spike pattern of the inputs."""
    rng = np.random.default_rng(5)
    sizes = [n_in, width, 3] if hidden else [n_in, 3]
    weights = [rng.integers(-128, 128, size=(b, a)).astype(np.int8) for a, b in zip(sizes[:-1], sizes[1:])]
    biases = [rng.normal(0, 10, n).astype(np.float32) for n in sizes[1:]]
    model = build_model(weights, [np.float32(60.0)] * (len(sizes) - 2), env_id="CartPole-v0",
                        feature_scale=[1.0] * (n_in // 2), T_sim=16, biases=biases, timing_mode=mode,
                        generator=generator)
    patterns = rng.permutation(1 << n_in)
    bits = (patterns[:, None] >> np.arange(n_in)) & 1
    rasters = np.resize(bits, (-(-(1 << n_in) // 16) * 16, n_in)).reshape(-1, 16, n_in).astype(np.float32)
    return model, rasters


@pytest.mark.parametrize("hidden", [True, False])
@pytest.mark.parametrize("mode", ["snntorch", "spinnaker2"])
def test_the_tabulated_first_layer_equals_the_numpy_engine_for_every_input_pattern(mode, hidden):
    from dsqn_backends import _emulator_numba_kernels as kernels

    model, rasters = every_input_pattern_case(mode, hidden=hidden)
    fast = EmulatorBackend(engine="numba")
    fast.prepare(model)
    assert model_blob(fast)[kernels.H_INPUT_TABLE] == 1   # the case does run the table
    recorded, ref = assert_matches_numpy_engine(fast, model, rasters)
    plain = fast.infer_batch(rasters)
    np.testing.assert_array_equal(plain.output, recorded.output)
    assert list(plain.counts) == list(recorded.counts)
    for b in (0, len(rasters) - 1):
        np.testing.assert_array_equal(fast.infer(rasters[b]).output, ref.infer(rasters[b]).output)


@pytest.mark.parametrize("n_in,width,summation,generator,tabulated", [
    (8, 24, "auto", "poisson", 1), (10, 24, "auto", "poisson", 0), (8, 24, "gather", "poisson", 0),
    (8, 24, "auto", "current", 0),
    (8, 256, "auto", "poisson", 1), (8, 257, "auto", "poisson", 0)])   # 256 x 256 float32 rows: the 256 KiB limit
def test_only_spike_fed_models_of_few_inputs_on_the_automatic_path_get_an_input_table(n_in, width, summation,
                                                                                       generator, tabulated):
    from dsqn_backends import _emulator_numba_kernels as kernels

    model, _ = every_input_pattern_case("snntorch", n_in, generator=generator, width=width)
    fast = EmulatorBackend(engine="numba", summation=summation)
    fast.prepare(model)
    assert model_blob(fast)[kernels.H_INPUT_TABLE] == tabulated
