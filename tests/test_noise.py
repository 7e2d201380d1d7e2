"""Tests of the counter-based noise (omniform_env.vision.noise): streams never overlap, draws are independent."""

import numpy as np
import pytest

from omniform_env.vision.noise import SENSOR_STREAMS, Streams, hash_keys, mix, normal_pair, uniform, uniform_pair

N_DRAWS = 1_000_000
R_BOUND = 0.005          # 5 standard deviations of a sample correlation of 1e6 independent draws


def _hashes(n=N_DRAWS):
    return hash_keys(np.uint64(12345), np.arange(n))


def _sensor_draws(h):
    """Every uniform the sensor's random quantities consume, by name, for hashes ``h``."""
    draws = {}
    for name in SENSOR_STREAMS.names:
        word = SENSOR_STREAMS.word(h, name)
        if name in ("priority", "order", "dropout", "outlier", "row"):
            draws[name] = uniform(word)
        else:                                            # (x, y) pairs
            draws[name + ".a"], draws[name + ".b"] = uniform_pair(word)
    return draws


def _worst_correlation(draws):
    """(largest |r| between two different draws, their names)."""
    names = list(draws)
    r = np.corrcoef(np.stack([draws[k] for k in names]))
    np.fill_diagonal(r, 0.0)
    i, j = np.unravel_index(np.argmax(np.abs(r)), r.shape)
    return abs(r[i, j]), (names[i], names[j])


def test_mix_is_splitmix64():
    # the first outputs of splitmix64 seeded with 0 (Vigna's reference implementation)
    state = np.arange(1, 4, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15) - np.uint64(0x9E3779B97F4A7C15)
    assert mix(state).tolist() == [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]


def test_streams_never_share_a_word():
    ranges = [set(SENSOR_STREAMS.words(n)) for n in SENSOR_STREAMS.names]
    assert sum(len(r) for r in ranges) == len(set().union(*ranges))
    s = Streams(a=2, b=1)
    assert list(s.words("a")) == [1, 2] and list(s.words("b")) == [3]
    h = _hashes(10)
    assert not np.array_equal(s.word(h, "a", 1), s.word(h, "b"))
    with pytest.raises(IndexError, match="stream 'b' has 1 word"):
        s.word(h, "b", 1)
    with pytest.raises(KeyError, match="unknown random stream 'c'"):
        s.word(h, "c")
    with pytest.raises(ValueError, match="stream 'x'"):
        Streams(x=0)


def test_draws_of_different_quantities_are_uncorrelated():
    draws = _sensor_draws(_hashes())
    worst, pair = _worst_correlation(draws)
    assert worst < R_BOUND, pair
    for name, u in draws.items():                       # and each is uniform on [0, 1)
        assert u.min() >= 0.0 and u.max() < 1.0
        assert abs(u.mean() - 0.5) < 0.002 and abs(u.var() - 1 / 12) < 0.001, name


def test_the_check_fails_on_the_old_overlapping_channels():
    """The first sensor's channels: normal(h, c) drew uniforms 2c and 2c + 1, so they overlapped."""
    def old_uniform(h, channel):
        return (mix(h ^ np.uint64(channel * 0x1000193 + 7)) >> np.uint64(11)).astype(np.float64) * 2.0 ** -53

    h = _hashes()
    noise_x, noise_y, drop, outlier = 1, 2, 3, 4          # _CH_NOISE, _CH_NOISE + 1, _CH_DROP, _CH_OUTLIER
    draws = {"noise_x.u1": old_uniform(h, 2 * noise_x), "noise_x.u2": old_uniform(h, 2 * noise_x + 1),
             "noise_y.u1": old_uniform(h, 2 * noise_y), "noise_y.u2": old_uniform(h, 2 * noise_y + 1),
             "dropout": old_uniform(h, drop), "outlier": old_uniform(h, outlier)}
    np.testing.assert_array_equal(draws["dropout"], draws["noise_x.u2"])   # the same uniform
    np.testing.assert_array_equal(draws["outlier"], draws["noise_y.u1"])
    worst, _ = _worst_correlation(draws)
    assert worst > 0.999 > R_BOUND


def test_normal_pair_is_standard_normal_and_float32_trig_costs_nothing():
    word = SENSOR_STREAMS.word(_hashes(), "pixel_noise")
    x, y = normal_pair(word)
    for z in (x, y):
        assert abs(z.mean()) < 0.005 and abs(z.var() - 1.0) < 0.01
        assert abs(np.mean(z ** 4) - 3.0) < 0.05                      # normal kurtosis
        assert abs(np.mean(np.abs(z) > 3.0) - 0.0027) < 0.0003        # the tails are there
    assert abs(np.corrcoef(x, y)[0, 1]) < R_BOUND
    assert abs(np.corrcoef(x ** 2, y ** 2)[0, 1]) < R_BOUND           # independent, not just uncorrelated
    # the same Box-Muller in float64 throughout: float32 cos/sin changes a draw by < 4e-6 sigma (4e-7 px)
    u1, u2 = uniform_pair(word)
    radius = np.sqrt(-2.0 * np.log(1.0 - u1))
    assert np.abs(x - radius * np.cos(2 * np.pi * u2)).max() < 4e-6
    assert np.abs(y - radius * np.sin(2 * np.pi * u2)).max() < 4e-6
