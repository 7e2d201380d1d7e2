"""Stages of the compiled pipeline (``perception/compiled.py``) against their NumPy twins in ``estimators``.

The twins sum in another order (pairwise, BLAS), so values agree to rounding and decisions exactly.
"""

import numpy as np
import pytest

pytest.importorskip("numba")

from omniform_env.numerics import chi2_quantiles  # noqa: E402
from omniform_env.perception import compiled, estimators  # noqa: E402
from omniform_env.perception.estimators import INLIER_PROBABILITY, SCALE_QUANTILE  # noqa: E402
from omniform_env.perception.tracker import _COMPILED_CONSTANTS, PREDICTION_BOUND  # noqa: E402

Z_GROUND = -1.0


def _camera(n=120, m=5, outliers=0.2, seed=0):
    """One camera's moments ``M (n, m, 6)``, its valid points and its uniforms: static ground plus outliers."""
    rng = np.random.default_rng(seed)
    r, a = rng.uniform(0.15, 0.85, (n, m)), rng.uniform(-np.pi, np.pi, (n, 1)) + 0.01 * np.arange(m)
    x, y = r * np.cos(a), r * np.sin(a)
    z = 0.5 * (x * x + y * y - 1.0)
    q = z / Z_GROUND
    s = q / (1.0 + z)
    u = np.stack([np.full(m, 0.4), 0.1 * np.sin(np.arange(m))], -1)            # (m, 2): one motion per frame
    f = np.stack([(s * x * x - q) * u[:, 0] + y * u[:, 1], s * x * y * u[:, 0] - x * u[:, 1]], -1)
    f += rng.normal(0.0, 0.004, f.shape)
    bad = rng.random(n) < outliers
    f[bad] += rng.normal(0.0, 0.2, (bad.sum(), m, 2))
    ok = rng.random(n) > 0.05
    M = estimators.flow_moments(np.stack([x, y], -1), f, Z_GROUND, ok, backend="numpy")
    return M, ok, rng.random((72, 2))


def _work(n, m, T):
    return compiled._work_arrays(n, m, T, 48, 2, np.zeros((1, n, 2 + 2 * m + 1)))[1]


def test_pair_hypotheses_are_the_numpy_pairs():
    M, ok, draws = _camera()
    n, m = ok.size, M.shape[1]
    cw = _work(n, m, draws.shape[0])
    compiled._valid_first(ok, n, cw.order)
    hyp = np.zeros((draws.shape[0], m, 2))
    compiled._pair_hypotheses(np.ascontiguousarray(M.reshape(n, 6 * m).T), cw.order, n, m, int(ok.sum()), draws, 0,
                              _COMPILED_CONSTANTS.pair_ridge, hyp)
    ref = estimators._pair_hypotheses(M[None], ok[None], ok.sum()[None], 0, None, draws[None])[0]
    np.testing.assert_allclose(hyp, ref, rtol=1e-12, atol=1e-15)


def test_residual_floor_is_the_numpy_floor():
    M, ok, _ = _camera(seed=1)
    n, m = ok.size, M.shape[1]
    Mt = np.ascontiguousarray(M.reshape(n, 6 * m).T)
    got = compiled._residual_floor(Mt, n, m, int(ok.sum()), 2 * m, _COMPILED_CONSTANTS.ridge_floor,
                                   _COMPILED_CONSTANTS.tiny)
    ref = estimators._residual_floor(M[None], ok[None], ok.sum()[None], np.array([2 * m]))[0]
    assert got == pytest.approx(ref, rel=1e-12)


def _compiled_consensus(M, ok, draws, start, consts):
    """``compiled._consensus`` of one camera (warm where ``start`` is given): ``inlier, u, tau2``."""
    n, m = ok.size, M.shape[1]
    D = 2 * m
    cw = _work(n, m, draws.shape[0])
    inlier, u = np.empty(n, bool), np.empty((m, 2))
    chi = [float(chi2_quantiles(p, D)) for p in (INLIER_PROBABILITY, SCALE_QUANTILE, 0.5)]
    warm = start is not None
    tau2 = compiled._consensus(np.ascontiguousarray(M.reshape(n, 6 * m).T),
                               ok, n, m, int(ok.sum()), D, draws, start if warm else np.zeros((m, 2)), warm, *chi,
                               consts, cw, inlier, u)
    return inlier, u, tau2


@pytest.mark.parametrize("score_points, n_refits", [(None, None), (64, 1), (32, 2)],
                         ids=["default", "64_points_1_refit", "32_points_2_refits"])
@pytest.mark.parametrize("warm", [False, True], ids=["cold", "warm_with_a_new_frame"])
def test_consensus_is_consensus_from_moments(warm, score_points, n_refits):
    M, ok, draws = _camera(seed=2)
    m = M.shape[1]
    options = {"score_points": score_points, "n_refits": n_refits}
    inlier_ref, u_ref, tau2_ref = estimators.consensus_from_moments(M[None], ok[None], np.ones((1, m), bool),
                                                                    draws=draws[None], **options)
    start = None
    if warm:                                        # last step's fit, shifted: its newest frame unknown
        start = np.concatenate([u_ref[0, 1:], np.full((1, 2), np.nan)])
        inlier_ref, u_ref, tau2_ref = estimators.consensus_from_moments(
            M[None], ok[None], np.ones((1, m), bool), draws=draws[None], warm_start=start[None], **options)
    consts = _COMPILED_CONSTANTS._replace(score_points=score_points or 0,
                                          n_refits=estimators.N_REFITS if n_refits is None else n_refits)
    inlier, u, tau2 = _compiled_consensus(M, ok, draws, start, consts)
    assert 0.6 < inlier.mean() < 0.9                                    # the outliers found, most points kept
    np.testing.assert_array_equal(inlier, inlier_ref[0])
    np.testing.assert_allclose(u, u_ref[0], rtol=1e-10, atol=1e-13)
    assert tau2 == pytest.approx(float(tau2_ref[0]), rel=1e-10)


@pytest.mark.parametrize("warm", [False, True], ids=["cold", "warm_with_a_new_frame"])
def test_consensus_scored_on_every_valid_point_is_the_default_bit_for_bit(warm):
    """``score_points`` = the valid points' count (the scored rows end before the last row) or more: the
    default consensus exactly; fewer points: another consensus (the option is read)."""
    M, ok, draws = _camera(seed=3, outliers=0.3)
    m = M.shape[1]
    start = np.concatenate([np.tile([[0.4, 0.0]], (m - 1, 1)), np.full((1, 2), np.nan)]) if warm else None
    ok[-3:] = False                                                      # the last valid point is not the last row
    ref = _compiled_consensus(M, ok, draws, start, _COMPILED_CONSTANTS)
    for points in (int(ok.sum()), ok.size):
        got = _compiled_consensus(M, ok, draws, start, _COMPILED_CONSTANTS._replace(score_points=points))
        for a, b in zip(got, ref):
            np.testing.assert_array_equal(a, b)
    few = _compiled_consensus(M, ok, draws, start, _COMPILED_CONSTANTS._replace(score_points=8, n_refits=0))
    assert not np.array_equal(few[1], ref[1])


def _numpy_pipeline(B, m=5):
    from omniform_env.perception.tracker import VisionPipeline
    from omniform_env.vision import SensorConfig

    pipe = VisionPipeline(Z_GROUND, 0.1, SensorConfig.from_dict({"window": m}), batch=B, compiled=False)
    pipe.resize(B)
    return pipe


def test_predict_is_the_numpy_prediction():
    from omniform_env.perception.tracker import PipelineState

    B, m = 6, 5
    rng = np.random.default_rng(4)
    pipe = _numpy_pipeline(B, m)
    pipe.pred[:], pipe.gd[:] = rng.uniform(-0.5, 0.5, (B, 2)), rng.normal(0.0, 0.05, (B, 2))
    u = rng.normal(0.0, 0.3, (B, m, 2))
    u[1, -1, 0], u[2, -1, 1] = np.nan, np.inf                          # the NumPy twin's nan_to_num cases
    hold = np.array([False, False, False, True, False, True])
    ref = pipe._predict(slice(None), u, hold)
    state = PipelineState(*(getattr(pipe, name) for name in PipelineState._fields))
    got = np.array([compiled._predict(c, hold[c], state, u[c], Z_GROUND, pipe.dt, PREDICTION_BOUND)
                    for c in range(B)])
    np.testing.assert_allclose(got, ref, rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(got[hold], pipe.pred[hold])


def test_rigid_check_is_the_numpy_rigid_check():
    from omniform_env.geometry.camera import interaction_matrices

    C, m = 30, 5
    rng = np.random.default_rng(5)
    pipe = _numpy_pipeline(1, m)
    mid = rng.uniform(-0.4, 0.4, (C, 1, 2)) + 0.002 * np.arange(m)[:, None]            # (C, m, 2)
    _, G = interaction_matrices(mid, Z_GROUND)                                          # (C, m, 2, 3)
    theta = rng.normal(0.0, 0.3, (m, 3))
    fl = np.einsum("cjik,jk->cji", G, theta) + rng.normal(0.0, 1e-3, (C, m, 2))
    fl[:2] += rng.normal(0.0, 0.05, (2, m, 2))                                          # two points that do not fit
    group = rng.random(C) < 0.8
    group[:2] = True
    fmask = np.arange(m) >= 1                                                           # the oldest frame not valid
    tau2 = 2.5e-4                                      # limit 1e-3: the fitting points' residuals are below 1.3e-4
    ref = pipe._rigid_check(group[None], mid[None], fl[None], fmask[None], np.array([tau2]))[0]
    pts = np.zeros((1, C, 2 + 2 * m + 1))
    pts[0, :, 2:2 + 2 * m] = fl.reshape(C, 2 * m)
    cw_, _, gw, rw = compiled._work_arrays(C, m, 8, C, 2, pts)
    cw_.midx[:], cw_.midy[:], cw_.fmask[:] = mid[..., 0].T, mid[..., 1].T, fmask
    gw.cand[:C], gw.group[:C] = np.arange(C), group
    k = _COMPILED_CONSTANTS
    compiled._rigid_check(pts, 0, C, tau2, Z_GROUND, k.rigid_factor, k.ridge_floor, k.tiny, cw_, gw, rw)
    assert not ref[:2].any() and ref[2:].sum() > 10                                    # the check decided something
    np.testing.assert_array_equal(gw.group[:C], ref)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_moments_are_track_geometry_and_flow_moments(dtype):
    """``compiled._moments``: the frames' geometry bit for bit, the moments to rounding (masked frames and points 0)."""
    from omniform_env.perception.tracker import track_geometry

    rng = np.random.default_rng(5)
    K, m, dt, frames = 40, 5, 0.1, 3
    pts = np.zeros((1, K, 2 + 2 * m + 1), dtype)
    pts[0, :, :2] = rng.uniform(-0.7, 0.7, (K, 2))
    pts[0, :, 2:2 + 2 * m] = rng.normal(0.0, 0.3, (K, 2 * m))
    pts[0, :, -1] = rng.random(K) > 0.2
    p, fl, ok, fmask, mid = track_geometry(pts, np.array([frames]), m, dt)
    ref = estimators.flow_moments(mid, fl, Z_GROUND, ok, fmask, backend="numpy")[0]      # (K, m, 6)
    cw_ = compiled._work_arrays(K, m, 8, 8, 2, pts)[0]
    cw_.fmask[:] = fmask[0]
    t = pts.dtype.type
    compiled._moments(pts, 0, cw_.fmask, t(0.5 * dt), t(1.0), t(0.5), t(1.0 / Z_GROUND), cw_.ok, cw_.keep, cw_.px,
                      cw_.py, cw_.bx, cw_.by, cw_.flx, cw_.fly, cw_.midx, cw_.midy, cw_.Mt)
    np.testing.assert_array_equal(cw_.ok, ok[0])
    np.testing.assert_array_equal(np.stack([cw_.px, cw_.py], -1), p[0])
    np.testing.assert_array_equal(np.stack([cw_.midx, cw_.midy], -1), mid[0].transpose(1, 0, 2))
    np.testing.assert_array_equal(np.stack([cw_.flx, cw_.fly], -1), fl[0].transpose(1, 0, 2))
    got = cw_.Mt[:, :K].reshape(m, 6, K).transpose(2, 0, 1)
    np.testing.assert_allclose(got, ref, rtol=1e-6 if dtype == np.float32 else 1e-12, atol=1e-12)
    assert not got[:, :m - frames].any() and not got[~ok[0]].any()


def test_residual_floor_bound_bounds_the_floor_and_floor_max_is_max():
    """The cheap bound is never below the floor (whatever the sum's order rounds), NaN where a moment is; and
    ``_floor_max`` is ``max(x, floor)`` on both sides of the floor."""
    rng = np.random.default_rng(7)
    k = _COMPILED_CONSTANTS
    for _ in range(200):
        n, m = int(rng.integers(1, 300)), int(rng.integers(1, 6))
        Mt = np.zeros((6 * m, n + 8))
        scale = 10.0 ** rng.uniform(-300, 300)
        Mt[0::6, :n] = rng.random((m, n)) ** 8 * scale                      # >= 0, spread over many magnitudes
        count, D = int(rng.integers(0, n + 1)), 2 * int(rng.integers(0, m + 1))
        floor = compiled._residual_floor(Mt, n, m, count, D, k.ridge_floor, k.tiny)
        bound = compiled._residual_floor_bound(Mt, n, m, count, D, k.ridge_floor, k.tiny)
        assert bound >= floor
        fl = np.array([bound, 0.0, 0.0])
        for x in (floor * (1 - 1e-15), floor, floor * (1 + 1e-15), bound, 2 * bound, np.nan):
            assert np.array_equal(compiled._floor_max(x, fl, Mt, n, m, count, D, k.ridge_floor, k.tiny),
                                  max(x, floor), equal_nan=True)
    Mt[0, 0] = np.nan
    assert np.isnan(compiled._residual_floor_bound(Mt, n, m, count, D, k.ridge_floor, k.tiny))
