"""The compiled pipeline's exact replacements: the branch-free selection returns the value a sort does."""

import numpy as np
import pytest

pytest.importorskip("numba")

from omniform_env.perception import compiled  # noqa: E402


@pytest.mark.parametrize("n", [1, 2, 3, 7, 64, 257])
def test_select_value_is_the_kth_smallest_with_ties(n):
    rng = np.random.default_rng(n)
    for values in (rng.random(n), np.round(rng.random(n) * 4) / 4, np.full(n, 0.5),
                   np.concatenate([rng.random(n - 1), [np.inf]])[:n]):
        for k in sorted({0, n // 4, n // 2, n - 1}):
            buf = np.empty(4 * n)                      # the selection's input and scratch
            buf[:n] = values
            assert compiled._select_value(buf, n, k) == np.sort(values)[k]


def test_masked_quantile_skips_masked_and_non_finite_values():
    rng = np.random.default_rng(0)
    values = rng.random(200)
    values[::17] = np.nan
    values[::23] = np.inf
    mask = rng.random(200) < 0.7
    keep = np.sort(values[mask & np.isfinite(values)])
    for q in (0.0, 0.25, 0.5, 1.0):
        got = compiled._masked_quantile(values, mask, q, -1.0, np.empty(800))
        assert got == keep[max(int(np.floor(q * (keep.size - 1))), 0)]
    assert compiled._masked_quantile(values, np.zeros(200, bool), 0.5, -1.0, np.empty(800)) == -1.0


@pytest.mark.parametrize("n", [61, 200, 256])
def test_select_value_where_the_samples_miss_the_rank(n):
    # the 15 evenly spaced samples are all 100 while every other value is below 1: the bracket
    # [100, 100] holds no rank but the top ones, so the selection falls back to the full quickselect
    rng = np.random.default_rng(n)
    values = rng.random(n)
    values[[((s + 1) * n) // 16 for s in range(15)]] = 100.0
    for k in sorted({0, n // 4, n // 2, n - 16, n - 1}):
        buf = np.empty(4 * n)
        buf[:n] = values
        assert compiled._select_value(buf, n, k) == np.sort(values)[k]
