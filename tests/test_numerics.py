"""Tests of omniform_env.numerics: the shared helpers against closed forms and direct computations."""

import math

import numpy as np
import pytest

from omniform_env.numerics import (
    as_batch,
    chi2_quantiles,
    connected_components,
    masked_quantile,
    normal_quantile,
    solve_2x2,
)


def _chi2_even_quantile(p: float, dof: int) -> float:
    """Exact quantile for even dof: the survival function is exp(-x/2) sum_k (x/2)^k / k!, k < dof/2."""
    def sf(x):
        return math.exp(-x / 2) * sum((x / 2) ** k / math.factorial(k) for k in range(dof // 2))
    lo, hi = 0.0, 200.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sf(mid) > 1 - p else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("dof, bound", [(2, 0.024), (4, 0.015), (6, 0.011), (10, 0.006)])
def test_chi2_quantile_error_is_as_documented(dof, bound):
    exact = _chi2_even_quantile(0.999, dof)
    rel = abs(float(chi2_quantiles(0.999, dof)) / exact - 1)
    assert rel < bound
    if dof == 2:
        assert rel > 0.02       # the docstring's 2.3 %: not below 1 % at dof 2


def test_normal_quantile_known_values():
    assert normal_quantile(0.5) == pytest.approx(0.0, abs=1e-12)
    assert normal_quantile(0.975) == pytest.approx(1.959963985, abs=1e-8)


def test_solve_2x2_matches_linalg_and_floors_det():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(2, 3, 2, 2))
    b = rng.normal(size=(2, 3, 2))
    x, det = solve_2x2(A, b)
    np.testing.assert_allclose(x, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-10)
    np.testing.assert_allclose(det, np.linalg.det(A), rtol=1e-10)
    x, det = solve_2x2(np.zeros((2, 2)), np.ones(2), det_floor=1e-6)
    assert det == 1e-6 and np.all(np.isfinite(x))


def test_masked_quantile_and_empty():
    v = np.array([[5.0, 1.0, 3.0, np.nan], [1.0, 2.0, 3.0, 4.0]])
    m = np.array([[1, 1, 1, 1], [0, 0, 0, 0]], bool)
    out = masked_quantile(v, m, 0.5, empty=-1.0)
    assert out.tolist() == [3.0, -1.0]          # NaN is skipped; no entries: the empty value
    assert masked_quantile(np.arange(10.0), np.ones(10, bool), 0.25) == 2.0


def test_connected_components_chain_and_batch():
    n = 9
    chain = np.zeros((n, n), bool)
    idx = np.arange(n - 1)
    chain[idx, idx + 1] = chain[idx + 1, idx] = True
    chain[4, 5] = chain[5, 4] = False           # two chains: 0..4 and 5..8
    labels = connected_components(np.stack([chain, np.zeros_like(chain)]))
    assert labels[0].tolist() == [0] * 5 + [5] * 4
    assert labels[1].tolist() == list(range(n))


def test_as_batch_names_the_argument():
    with pytest.raises(ValueError, match="pixels must have shape"):
        as_batch(np.zeros((3, 4)), 2, "pixels")


def test_norm2_is_linalg_norm_bit_for_bit():
    from omniform_env.numerics import norm2

    rng = np.random.default_rng(0)
    for shape in [(2,), (7, 2), (3, 4, 2)]:
        v = rng.normal(0.0, 10.0, shape) * rng.choice([1e-200, 1.0, 1e150], shape)
        np.testing.assert_array_equal(norm2(v), np.linalg.norm(v, axis=-1))
    assert norm2(np.array([3.0, 4.0])) == 5.0
