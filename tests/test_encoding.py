"""Host-side encoding, spike lists and decoding, checked against hand-worked values."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from dsqn_sdk.decoding import decode_action
from dsqn_sdk.encoding import Encoder, signed_split
from dsqn_sdk.spikes import SpikeInputError, as_raster, raster_to_spike_lists, validate_spike_lists


def encoder(generator, T=10, scale=(1.0, 2.0)):
    return Encoder(generator=generator, feature_scale=np.asarray(scale, dtype=np.float64), clip_max=1.0, T_sim=T)


def test_signed_split_interleaves_positive_and_negative_channels():
    assert signed_split(np.array([0.5, -0.25, 0.0])).tolist() == [0.5, 0.0, 0.0, 0.25, 0.0, 0.0]


def test_rates_divide_by_the_feature_scale_and_saturate_at_one():
    # feature 0: 3.0 / 1.0 -> 1 (saturated); feature 1: -1.0 / 2.0 -> 0.5 on the negative channel
    assert encoder("regular").rates(np.array([3.0, -1.0])).tolist() == [1.0, 0.0, 0.0, 0.5]


def test_regular_code_is_evenly_spaced():
    raster = encoder("regular", T=10).raster(np.array([0.5, -2.0]))
    # p = 0.5: spike at t iff floor((t+1)/2) > floor(t/2), i.e. odd ticks; p = 1 on channel 3: every tick
    assert np.flatnonzero(raster[:, 0]).tolist() == [1, 3, 5, 7, 9]
    assert raster[:, 1].sum() == 0 and raster[:, 2].sum() == 0
    assert raster[:, 3].tolist() == [1.0] * 10


def regular_by_the_spec(obs, scale, clip_max, T):
    """The spec's regular code in plain NumPy: p = clip(signed split of obs / scale, 0, clip_max); a spike at
    tick t iff floor((t + 1) p) > floor(t p)."""
    x = np.asarray(obs, dtype=np.float64) / scale
    p = np.clip(np.stack([np.maximum(x, 0.0), np.maximum(-x, 0.0)], axis=-1).reshape(*x.shape[:-1], -1), 0.0,
                clip_max)
    t = np.arange(T, dtype=np.float64)[:, None]
    return (np.floor((t + 1) * p[..., None, :]) > np.floor(t * p[..., None, :])).astype(np.float32)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_regular_rasters_follow_the_spec_bit_for_bit_at_awkward_values(dtype):
    """Rates on tick boundaries, zeros of both signs, NaN, infinities, a zero scale, a saturated clip."""
    rng = np.random.default_rng(4)
    scale = np.array([0.21, 1.0, 2.4, 0.0, 3.0, 1e-3])
    awkward = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1e-300, 0.5, 0.25, 0.1, 1 / 3, 0.7, -0.6, 5.0])
    obs = rng.normal(0, 1.5, size=(64, 6))
    some = rng.random(obs.shape) < 0.4
    obs[some] = rng.choice(awkward, size=int(some.sum()))
    with np.errstate(all="ignore"):
        obs[:8] = scale * rng.choice(awkward, size=(8, 6))   # rates exactly on tick boundaries
        obs = obs.astype(dtype)
    for clip_max, T in ((1.0, 10), (0.3, 23)):
        enc = Encoder(generator="regular", feature_scale=scale, clip_max=clip_max, T_sim=T)
        with np.errstate(all="ignore"):
            expected = regular_by_the_spec(obs, scale, clip_max, T)
            batch = enc.rasters(obs, 0, np.arange(64), np.zeros(64, dtype=np.int64))
            single = np.stack([enc.raster(o) for o in obs])
        assert batch.dtype == single.dtype == np.float32
        np.testing.assert_array_equal(batch, expected)
        np.testing.assert_array_equal(single, expected)
    assert expected.any() and not expected.all()


def test_current_generator_injects_the_rate_every_tick_and_has_no_spike_list_form():
    enc = encoder("current", T=4)
    raster = enc.raster(np.array([0.25, -1.0]))
    assert raster.tolist() == [[0.25, 0.0, 0.0, 0.5]] * 4
    with pytest.raises(ValueError, match="no spike-list form"):
        enc.spike_lists(np.array([0.25, -1.0]))


def test_poisson_rate_matches_the_probability():
    enc = encoder("poisson", T=20_000, scale=(1.0, 1.0))
    raster = enc.raster(np.array([0.3, -0.05]), seed=1, episode=2, step=3)
    n = raster.shape[0]
    for channel, p in ((0, 0.3), (3, 0.05)):
        sigma = np.sqrt(n * p * (1 - p))
        assert abs(raster[:, channel].sum() - n * p) < 5 * sigma
    assert raster[:, 1].sum() == 0 and raster[:, 2].sum() == 0


def test_poisson_keys_select_different_streams():
    enc = encoder("poisson", T=50, scale=(1.0, 1.0))
    obs = np.array([0.5, -0.5])
    a = enc.raster(obs, 0, 0, 0)
    assert np.array_equal(a, enc.raster(obs, 0, 0, 0))
    assert not np.array_equal(a, enc.raster(obs, 0, 0, 1))
    assert not np.array_equal(a, enc.raster(obs, 0, 1, 0))
    assert not np.array_equal(a, enc.raster(obs, 1, 0, 0))


_CHILD = """
import numpy as np
from dsqn_sdk.encoding import Encoder
enc = Encoder(generator="poisson", feature_scale=np.array([2.4, 3.0, 0.21, 3.0]), clip_max=1.0, T_sim=10)
print(repr(enc.spike_lists(np.array([0.1, -0.7, 0.05, 1.3]), seed=7, episode=3, step=42)))
"""


def test_same_key_gives_byte_identical_spike_lists_in_two_processes():
    outputs = [subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, check=True).stdout
               for _ in range(2)]
    assert outputs[0] == outputs[1]
    assert outputs[0].startswith(b"{0: [")


def test_spike_lists_round_trip_through_a_raster():
    raster = encoder("poisson", T=12).raster(np.array([0.6, -1.4]), 3, 1, 4)
    lists = raster_to_spike_lists(raster)
    assert all(ticks == sorted(set(ticks)) for ticks in lists.values())
    assert np.array_equal(as_raster(lists, 4, 12), raster)


@pytest.mark.parametrize("spikes, message", [
    ({4: [0]}, "out of range"),
    ({-1: [0]}, "out of range"),
    ({0: [10]}, "outside the window"),
    ({0: [-1]}, "outside the window"),
    ({0: [3, 2]}, "not strictly increasing"),
    ({0: [2, 2]}, "not strictly increasing"),
    ({0: [1.5]}, "not an integer"),
    ({True: [1]}, "not an integer"),
    ({"0": [1]}, "not an integer"),
    ({0: "12"}, "list of integers"),
])
def test_bad_spike_lists_are_refused_with_the_problem_named(spikes, message):
    with pytest.raises(SpikeInputError, match=message):
        validate_spike_lists(spikes, n_inputs=4, T_sim=10)


def test_raster_of_the_wrong_shape_is_refused():
    with pytest.raises(SpikeInputError, match="expected \\(10, 4\\)"):
        as_raster(np.zeros((4, 10), dtype=np.float32), 4, 10)


def test_decoding_takes_the_lowest_index_on_ties():
    assert decode_action(np.array([1.0, 3.0, 3.0])) == 1
    assert decode_action(np.array([[2.0, 2.0], [0.0, 1.0]])).tolist() == [0, 1]
