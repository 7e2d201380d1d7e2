"""The paper's estimators: ego-motion (eq. 14), the leader term (eq. 15) and the static-ground consensus.

Pure functions on NumPy arrays. Image points are normalised coordinates of
eq. (1) (see :mod:`omniform_env.geometry.camera`); flows are image velocities in
image units per unit time.
"""

from __future__ import annotations

import numpy as np

from ..backend import Backend, get_backend
from ..checks import check_integer
from ..geometry.camera import interaction_matrices
from ..numerics import RIDGE, TINY, as_batch, as_float_batch, chi2_quantiles, masked_quantile, solve_2x2

__all__ = ["ego_motion", "leader_term", "static_ground_consensus", "rigid_motion_frames", "flow_moments",
           "moment_residuals", "ego_motion_from_moments", "consensus_from_moments", "INLIER_PROBABILITY",
           "SCALE_QUANTILE", "PAIR_RIDGE", "REFIT_RIDGE", "N_REFITS", "MOMENTS"]

SINGULAR = 1e-14
"""A 2 x 2 normal matrix counts as singular when det < SINGULAR * trace^2."""

INLIER_PROBABILITY = 0.999
"""A point is an inlier of a motion when its residual is below this chi-square quantile of the noise."""

SCALE_QUANTILE = 0.25
"""Least quantile of squares: the noise scale is set by this quantile of a hypothesis' residuals."""

PAIR_RIDGE = 1e-12
"""Absolute ridge on the 2 x 2 normal matrix of a two-point hypothesis (a pair on x = 0 stays finite)."""

REFIT_RIDGE = 1e-15
"""Absolute ridge on the 2 x 2 normal matrix of a refit on the inliers."""

N_REFITS = 3
"""Least-squares refits on the inliers after the sample consensus (at most: they stop at a fixed point).
Read by :func:`consensus_from_moments` when called, by a tracker's pipeline when it is built."""


def _weights(weights, shape, name="weights") -> np.ndarray:
    if weights is None:
        return np.ones(shape)
    w = np.asarray(weights, dtype=np.float64)
    try:
        return np.broadcast_to(w, shape)
    except ValueError:
        raise ValueError(f"{name} must broadcast to {shape}, got {w.shape}") from None


def ego_motion(pixels, flows, z_ground, weights=None) -> np.ndarray:
    """Eq. (14) by weighted least squares: u_f = argmin sum_i w_i |flow_i - H(p_i) u|^2.

    ``pixels``: ``(..., n, 2)`` of static (background) points inside the unit
    disk; ``flows``: ``(..., n, 2)`` their measured flows (the same batch shape,
    or broadcastable: put frames on a leading axis to get one u_f per frame);
    ``weights``: ``(..., n)``, optional, non-negative (0/1 is a mask);
    ``z_ground < 0``. Returns ``u_f = (v_f, omega_f)`` of shape ``(..., 2)``.

    One point with x != 0 already determines u_f (H is invertible there, eq. 14);
    where the weighted points leave the normal matrix singular (no points, or all
    on x = 0) the result is NaN, so callers must check :func:`numpy.isfinite`.

    >>> from omniform_env.geometry.camera import interaction_matrices
    >>> p = np.array([[0.5, 0.1], [-0.3, 0.4]])
    >>> f = (interaction_matrices(p, -1.0)[0] @ [0.5, 0.2])
    >>> ego_motion(p, f, -1.0).round(9).tolist()
    [0.5, 0.2]
    """
    p = as_batch(pixels, 2, "pixels")
    f = as_batch(flows, 2, "flows")
    H, _ = interaction_matrices(p, z_ground)                      # (..., n, 2, 2)
    batch = np.broadcast_shapes(H.shape[:-2], f.shape[:-1])
    w = _weights(weights, batch)
    HtH = np.einsum("...n,...nki,...nkj->...ij", w, H, H)        # normal matrix (..., 2, 2)
    Htf = np.einsum("...n,...nki,...nk->...i", w, H, f)
    u, det = solve_2x2(HtH, Htf)                                 # NaN-free where singular: checked below
    scale = np.einsum("...ii->...", HtH) ** 2
    ok = np.abs(det) > SINGULAR * np.maximum(scale, TINY)
    return np.where(ok[..., None], u, np.nan)


def leader_term(pixels, flows, u_f, z_ground, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (15): the external input G(p_l) d_lf = flow_l - H(p_l) u_f at the followed robot.

    ``pixels``, ``flows``: ``(..., n, 2)`` of the ``n`` points segmented as the
    followed robot (``n = 1`` for a single point); ``weights``: ``(..., n)``
    optional (0/1 is a mask); ``u_f``: ``(..., 2)``, e.g. from :func:`ego_motion`.
    Several points are summarised by their (weighted) mean pixel and mean flow:
    the flow field of a rigid footprint is smooth, so the mean flow equals the
    flow at the mean pixel up to second order in the footprint's image size.
    Returns ``(pixel, Gd)``, each ``(..., 2)``; NaN where the weights sum to 0.

    >>> from omniform_env.geometry.camera import interaction_matrices
    >>> H, G = interaction_matrices([0.5, 0.3], -1.0)
    >>> f = H @ [0.5, 0.1] + G @ [0.2, -0.1, 0.05]
    >>> pix, Gd = leader_term([[0.5, 0.3]], [f], [0.5, 0.1], -1.0)
    >>> np.allclose(Gd, G @ [0.2, -0.1, 0.05])
    True
    """
    p = as_batch(pixels, 2, "pixels")
    f = as_batch(flows, 2, "flows")
    u = as_batch(u_f, 2, "u_f")
    batch = np.broadcast_shapes(p.shape[:-1], f.shape[:-1])
    w = _weights(weights, batch)
    total = w.sum(-1)
    safe = np.where(total > 0, total, 1.0)[..., None]
    mean_p = np.einsum("...n,...nk->...k", w, np.broadcast_to(p, batch + (2,))) / safe
    mean_f = np.einsum("...n,...nk->...k", w, np.broadcast_to(f, batch + (2,))) / safe
    H, _ = interaction_matrices(mean_p, z_ground)
    Gd = mean_f - np.einsum("...ij,...j->...i", H, u)
    empty = (total <= 0)[..., None]
    return np.where(empty, np.nan, mean_p), np.where(empty, np.nan, Gd)



def flow_moments(pixels, flows, z_ground, mask=None, frame_mask=None, *,
                 backend: str | Backend | None = None) -> np.ndarray:
    """Per point and frame, the sufficient statistics of eq. (14)'s least squares ``flow = H(p) u``.

    ``pixels``: ``(..., n, 2)`` or ``(..., n, m, 2)`` (one per frame); ``flows``:
    ``(..., n, m, 2)``; ``mask (..., n)`` valid points, ``frame_mask (..., m)``
    valid frames. Returns ``(..., n, m, 6)``: ``[|f|^2, (H^T f)_0, (H^T f)_1,
    (H^T H)_00, (H^T H)_01, (H^T H)_11]``, zero where masked. Any weighted sum of
    them is a normal equation of eq. (14) (:func:`ego_motion_from_moments`) and
    ``|f - H u|^2 = |f|^2 - 2 u . H^T f + u^T H^T H u`` (:func:`moment_residuals`).

    Precision: the moments are float64, because that residual is a difference of
    terms up to 1e3 times larger than a noise-level residual (1e12 times on
    noise-free data). Float32 ``pixels`` and ``flows`` keep the geometry (H) in
    float32: the products of float32 numbers are exact in float64, so the
    moments are those of a model perturbed by 6e-8 relative (3e-8 image units/s
    on a flow of 0.5, over 1e5 times below the sensor's flow noise of 0.01).

    ``backend`` (:func:`~omniform_env.backend.get_backend`; None: the default) runs the
    compiled kernel where it is compiled and the inputs suit it: the same moments bit for bit.
    """
    batch, (n, m), M, _, _ = _moments_flat(pixels, flows, z_ground, mask, frame_mask, get_backend(backend))
    return M.reshape(batch + (n, m, MOMENTS))


def moment_residuals(moments, u, frames=None) -> np.ndarray:
    """``|f - H u|^2`` summed over the frames, from :func:`flow_moments` ``(..., n, m, 6)``.

    ``u``: ``(..., T, m, 2)``, T hypotheses of the per-frame own motion;
    ``frames``: ``(..., m)`` bool, sum over these frames only (default all).
    Returns ``(..., T, n)``, clipped at zero (the expansion can round below it),
    one matrix product per batch entry.

    >>> p, u = np.array([[0.5, 0.1], [-0.3, 0.4]]), np.array([[0.5, 0.2]])
    >>> f = (interaction_matrices(p, -1.0)[0] @ u[0])[:, None]
    >>> M = flow_moments(p, f + [0.01, 0.0], -1.0)
    >>> moment_residuals(M, u[None]).round(12).tolist()
    [[0.0001, 0.0001]]
    """
    M = np.asarray(moments, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    n, m = M.shape[-3:-1]
    coef = _residual_coefficients(u)                              # (..., T, m, 6)
    if frames is not None:
        coef = coef * np.asarray(frames, bool)[..., None, :, None]
    e = np.matmul(coef.reshape(coef.shape[:-2] + (m * MOMENTS,)),
                  np.swapaxes(M.reshape(M.shape[:-3] + (n, m * MOMENTS)), -1, -2))
    return np.maximum(e, 0.0)


def ego_motion_from_moments(moments, weights=None, ridge: float = 0.0) -> np.ndarray:
    """Eq. (14) by weighted least squares from :func:`flow_moments` of one frame, ``(..., n, 6)``.

    The same estimate as :func:`ego_motion` on the points the moments were built
    from (``weights (..., n)``; 0/1 is a mask), NaN where the normal matrix is
    singular; ``ridge`` is added to its diagonal. Returns ``(..., 2)``.
    """
    M = np.asarray(moments, dtype=np.float64)
    if weights is None:
        S = M.sum(-2)
    else:
        w = np.broadcast_to(np.asarray(weights, np.float64), M.shape[:-1])
        S = np.matmul(w[..., None, :], M)[..., 0, :]
    u, ok = _solve_moment_sums(S, ridge)
    return np.where(ok[..., None], u, np.nan)


def static_ground_consensus(pixels, flows, z_ground, mask=None, frame_mask=None, rng=None, *,
                            noise_std=None, n_hypotheses: int = 200, quantile: float = SCALE_QUANTILE,
                            warm_start=None):
    """Robust fit of the static-ground flow model, eq. (12) with d = 0: flow_ij = H(p_ij) u_j.

    One unknown ``u_j = (v_f, omega_f)`` per frame (eq. 14), fitted to all
    frames at once by sample consensus over random pairs of points: the
    hypothesis with the lowest ``quantile`` of residuals sets the noise scale
    (least quantile of squares: the background is the largest group, not
    necessarily a majority), the MSAC score picks the hypothesis, up to three
    least-squares refits on the inliers polish it and re-estimate the scale
    (fewer when the inliers stop changing: a fixed point). A point is an inlier
    when its squared residual over the valid frames is below the
    :data:`INLIER_PROBABILITY` (0.999) chi-square quantile of that scale.

    ``pixels``: ``(..., n, 2)`` or ``(..., n, m, 2)`` (one per frame);
    ``flows``: ``(..., n, m, 2)``; ``mask``: ``(..., n)`` valid points;
    ``frame_mask``: ``(..., m)`` valid frames; ``noise_std``: flow noise per
    component if known. Batched over the leading axes with no loop over them.

    ``warm_start``: ``(..., m, 2)``, an extra hypothesis tried before the
    ``n_hypotheses`` random pairs, e.g. last step's estimate shifted by one
    frame; its NaN frames (the newest one) are filled by eq. (14) on the points
    whose residuals over its known frames are in their lowest ``quantile``.
    With a good warm start a few random pairs suffice (a tracker uses 8, not 64).

    Returns ``(inlier (..., n) bool, u (..., m, 2), tau2 (...))`` where ``tau2``
    is the squared-residual threshold used. With fewer than two valid points or
    no valid frame every valid point is an inlier and ``u`` is zero.
    """
    batch, (n, m), M, pm, fm = _moments_flat(pixels, flows, z_ground, mask, frame_mask)
    warm = None
    if warm_start is not None:
        warm = np.broadcast_to(np.asarray(warm_start, dtype=np.float64), batch + (m, 2)).reshape(-1, m, 2)
    inlier, u, tau2 = consensus_from_moments(M, pm, fm, rng, noise_std=noise_std, n_hypotheses=n_hypotheses,
                                             quantile=quantile, warm_start=warm)
    return inlier.reshape(batch + (n,)), u.reshape(batch + (m, 2)), tau2.reshape(batch)


def consensus_from_moments(moments, mask, frame_mask, rng=None, *, noise_std=None, n_hypotheses: int = 200,
                           quantile: float = SCALE_QUANTILE, warm_start=None, draws=None,
                           score_points: int | None = None, n_refits: int | None = None):
    """:func:`static_ground_consensus` on :func:`flow_moments` ``(B, n, m, 6)``, ``mask (B, n)``, ``frame_mask (B, m)``.

    For a caller that keeps the moments for other estimates (the tracker's own
    motion). ``warm_start``: ``(B, m, 2)`` or None. ``draws``: ``(B, T, 2)``
    uniforms in [0, 1) that pick the T random pairs instead of ``rng`` (so a
    caller can make each camera's hypotheses independent of how the batch is
    split). ``score_points``: the warm start's new frames, the noise scale and
    the scores are taken on the first ``score_points`` valid points of each
    camera (row order; None: all of them); the pairs are drawn and the inliers
    and refits taken over all valid points. ``n_refits``: the refits (None:
    :data:`N_REFITS`). Returns ``(inlier (B, n), u (B, m, 2), tau2 (B,))``.
    """
    M = np.asarray(moments, dtype=np.float64)
    B, n, m, _ = M.shape
    pm, fm = np.asarray(mask, bool), np.asarray(frame_mask, bool)
    D = 2 * fm.sum(1)                                            # residual dof: 2 per valid frame
    count = pm.sum(1)
    n_refits = check_integer(N_REFITS if n_refits is None else n_refits, "n_refits", low=0)
    if score_points is not None:
        score_points = check_integer(score_points, "score_points", low=1)
    if n == 0 or B == 0:
        return pm.copy(), np.zeros((B, m, 2)), np.zeros(B)
    rng = np.random.default_rng(rng) if draws is None else None
    scored = _score_mask(pm, score_points)
    u = _pair_hypotheses(M, pm, count, n_hypotheses, rng, draws)   # (B, T, m, 2)
    if warm_start is not None:
        warm = _complete_warm_start(M, scored, np.asarray(warm_start, np.float64), quantile)
        u = np.concatenate([warm[:, None], u], 1)
    e = moment_residuals(M, u)                                   # (B, T, n)
    floor = _residual_floor(M, pm, count, D)
    chi_inlier = chi2_quantiles(INLIER_PROBABILITY, D)          # once per call, not per refit
    inlier, u_ref, sigma2, tau2 = _msac(e, u, pm, D, chi_inlier, floor, noise_std, quantile, scored)
    inlier, u_ref, tau2 = _refit(M, pm, inlier, u_ref, sigma2, tau2, D, chi_inlier, floor, noise_std, n_refits)
    degenerate = (count < 2) | (D == 0)
    inlier = np.where(degenerate[:, None], pm, inlier)
    u_ref = np.where(degenerate[:, None, None], 0.0, u_ref)
    return inlier, u_ref, tau2


MOMENTS = 6
"""Numbers per point and frame in :func:`flow_moments`."""


def _moments_flat(pixels, flows, z_ground, mask, frame_mask, backend: Backend | None = None):
    """Flatten the batch to ``B``; returns ``batch, (n, m), moments (B, n, m, 6), mask (B, n), frame_mask (B, m)``."""
    f = as_float_batch(flows, 2, "flows")
    if f.ndim < 3:
        raise ValueError(f"flows must have shape (..., n, m, 2), got {f.shape}")
    batch, (n, m) = f.shape[:-3], f.shape[-3:-1]
    B = int(np.prod(batch, dtype=np.int64))
    f = f.reshape(B, n, m, 2)
    p = as_float_batch(pixels, 2, "pixels")
    per_frame = p.ndim == len(batch) + 3                          # (..., n, m, 2) vs (..., n, 2)
    try:
        p = np.broadcast_to(p if per_frame else p[..., None, :], batch + (n, m, 2)).reshape(B, n, m, 2)
    except ValueError:
        raise ValueError(f"pixels must have shape {batch + (n, 2)} or {batch + (n, m, 2)}, "
                         f"got {p.shape}") from None
    pm = np.ones((B, n), bool) if mask is None else \
        np.broadcast_to(np.asarray(mask, bool), batch + (n,)).reshape(B, n)
    fm = np.ones((B, m), bool) if frame_mask is None else \
        np.broadcast_to(np.asarray(frame_mask, bool), batch + (m,)).reshape(B, m)
    keep = pm[:, :, None] & fm[:, None, :]
    moments = _moments(p[..., 0], p[..., 1], f[..., 0], f[..., 1], z_ground, keep, get_backend(backend))
    return batch, (n, m), moments, pm, fm


def _compiled(x, y, fx, fy, keep, backend: Backend) -> bool:
    """Whether :func:`_moments` runs its compiled kernel: a compiled backend, and inputs it computes exactly alike."""
    return (backend.compiled and x.ndim == 3 and x.dtype in (np.float32, np.float64)
            and all(a.dtype == x.dtype and a.shape == x.shape for a in (y, fx, fy))
            and keep.shape == x.shape and keep.dtype == bool)


def _moments(x, y, fx, fy, z_ground, keep, backend: Backend) -> np.ndarray:
    """:func:`flow_moments` ``(..., 6)`` from pixel and flow components ``(...)``, zero where not ``keep``.

    H of eq. (12) entry by entry, in the inputs' precision (the formula of
    :func:`~omniform_env.geometry.camera.interaction_matrices` without building G;
    a test checks they agree): H = [[s x^2 - q, y], [s x y, -x]] with
    z = (x^2 + y^2 - 1) / 2, q = z / Z_ground, s = q / (1 + z). The products are
    taken in float64, so the six are the exact moments of one H (no mixed rounding).
    """
    if _compiled(x, y, fx, fy, keep, backend):
        flow_moments_into = backend.kernels("omniform_env.perception.kernels").flow_moments_into
        t = x.dtype.type
        M = np.empty(x.shape + (MOMENTS,))
        flow_moments_into(x, y, fx, fy, t(0.5), t(1.0), t(1.0 / float(z_ground)), keep, M)
        return M
    z = 0.5 * (x * x + y * y - 1.0)
    q = z * (1.0 / float(z_ground))
    s = q / (1.0 + z)
    h00, h10 = s * x * x - q, s * x * y                          # h01 = y, h11 = -x

    # the six factors cast to float64 once (their products are exact there), the moments built
    # moment-major (contiguous writes, the mask applied there), then laid out point-major once
    X = np.empty((6,) + np.broadcast_shapes(x.shape, fx.shape))
    for i, factor in enumerate((fx, fy, h00, h10, y, x)):
        X[i] = factor
    fx, fy, h00, h10, y, x = X
    G = np.empty((MOMENTS,) + X.shape[1:])
    term = np.empty(X.shape[1:])
    for k, (a, b, c, d, sign) in enumerate(((fx, fx, fy, fy, 1), (h00, fx, h10, fy, 1),   # |f|^2, H^T f
                                            (y, fx, x, fy, -1), (h00, h00, h10, h10, 1),   # H^T H: all six
                                            (h00, y, h10, x, -1), (y, y, x, x, 1))):       # from one rounded H
        np.multiply(a, b, out=G[k])
        np.multiply(c, d, out=term)
        (np.add if sign > 0 else np.subtract)(G[k], term, out=G[k])
    G *= keep
    M = np.empty(x.shape + (MOMENTS,))
    M[...] = np.moveaxis(G, 0, -1)
    return M


def _residual_coefficients(u) -> np.ndarray:
    """``(..., 6)`` coefficients of the moments in ``|f - H u|^2``: 1, -2 u_0, -2 u_1, u_0^2, 2 u_0 u_1, u_1^2."""
    u0, u1 = u[..., 0], u[..., 1]
    coef = np.empty(u.shape[:-1] + (MOMENTS,), np.result_type(u, np.float64))
    coef[..., 0] = 1.0
    coef[..., 1], coef[..., 2] = -2.0 * u0, -2.0 * u1
    coef[..., 3], coef[..., 4], coef[..., 5] = u0 * u0, 2.0 * u0 * u1, u1 * u1
    return coef


def _solve_moment_sums(S, ridge):
    """``u`` from summed moments ``S (..., 6)``: (H^T H + ridge I) u = H^T f; also ``ok``: not singular (eq. 14)."""
    a, b, d = S[..., 3] + ridge, S[..., 4], S[..., 5] + ridge     # solve_2x2 written out on the symmetric matrix
    det = a * d - b * b
    u = np.empty(S.shape[:-1] + (2,))
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(d * S[..., 1] - b * S[..., 2], det, out=u[..., 0])
        np.divide(a * S[..., 2] - b * S[..., 1], det, out=u[..., 1])
    scale = (S[..., 3] + S[..., 5] + 2 * ridge) ** 2
    return u, np.abs(det) > SINGULAR * np.maximum(scale, TINY)


def _pair_hypotheses(M, pm, count, n_hypotheses, rng, draws=None) -> np.ndarray:
    """``u (B, T, m, 2)``: eq. (14) per frame through random pairs of distinct valid points."""
    B, n = pm.shape
    if draws is None:
        T = max(int(n_hypotheses), 1)
        r1, r2 = rng.random((B, T)), rng.random((B, T))
    else:
        draws = np.asarray(draws, dtype=np.float64)
        if draws.ndim != 3 or draws.shape[0] != B or draws.shape[2] != 2 or draws.shape[1] < 1:
            raise ValueError(f"draws must have shape ({B}, T >= 1, 2), got {draws.shape}")
        T, r1, r2 = draws.shape[1], draws[..., 0], draws[..., 1]
    order = np.argsort(~pm, axis=1, kind="stable")               # valid points first
    c = np.maximum(count, 2)[:, None]
    k1 = np.floor(r1 * c).astype(np.int64)
    k2 = (k1 + 1 + np.floor(r2 * (c - 1)).astype(np.int64)) % c
    bi = np.arange(B)[:, None]
    first = order[bi, np.minimum(k1, n - 1)]                     # n = 1: a degenerate pair
    second = order[bi, np.minimum(k2, n - 1)]
    S = M[bi, first] + M[bi, second]                             # (B, T, m, 6)
    u, _ = _solve_moment_sums(S, PAIR_RIDGE)
    return np.where(np.isfinite(u), u, 0.0)                      # a singular pair: a hypothesis that loses


def _complete_warm_start(M, pm, warm, quantile) -> np.ndarray:
    """Fill the NaN frames of ``warm (B, m, 2)`` by eq. (14) on the points its known frames explain best."""
    known = np.all(np.isfinite(warm), -1)                        # (B, m)
    if known.all():
        return warm
    u_known = np.where(known[..., None], warm, 0.0)
    e = moment_residuals(M, u_known[:, None], frames=known)[:, 0]                 # (B, n) over known frames
    best = pm & (e <= masked_quantile(e, pm, quantile)[:, None])
    u_fill, ok = _solve_moment_sums(_weighted_sum(M, best), REFIT_RIDGE)
    u_fill = np.where(ok[..., None], u_fill, 0.0)
    return np.where(known[..., None], warm, u_fill)


def _weighted_sum(M, w) -> np.ndarray:
    """``sum_n w_n M_n``: ``M (B, n, m, 6)``, ``w (B, n)`` -> ``(B, m, 6)``, one matrix product per camera."""
    B, n, m, k = M.shape
    return np.matmul(w.astype(np.float64)[:, None, :], M.reshape(B, n, m * k))[:, 0].reshape(B, m, k)


def _score_mask(pm, score_points) -> np.ndarray:
    """The points the hypotheses are scored on: the first ``score_points`` valid ones of each row (None: all)."""
    if score_points is None:
        return pm
    return pm & (np.cumsum(pm, axis=1) <= score_points)


def _residual_floor(M, pm, count, D) -> np.ndarray:
    """Smallest threshold ``(B,)``: noise-free data leaves round-off only."""
    fsq = M[..., 0].sum((1, 2))                                  # masked points and frames are zero
    flow_scale2 = fsq / np.maximum(count * np.maximum(D, 1), 1)
    return RIDGE * flow_scale2 * D + TINY


def _inlier_threshold(sigma2, chi_inlier, floor) -> np.ndarray:
    """tau^2: the :data:`INLIER_PROBABILITY` chi-square quantile ``chi_inlier`` (D dof) of noise variance ``sigma2``."""
    return np.maximum(sigma2 * chi_inlier, floor)


def _msac(e, u, pm, D, chi_inlier, floor, noise_std, quantile, scored):
    """Noise scale by least quantile of squares, then the MSAC-best hypothesis and its inliers.

    The scale and the scores over the points of ``scored (B, n)``, the inliers over ``pm``.
    """
    B = e.shape[0]
    valid = np.broadcast_to(scored[:, None], e.shape)
    if noise_std is None:
        qe = masked_quantile(e, valid, quantile)                # (B, T)
        sigma2 = qe.min(1) / chi2_quantiles(quantile, D)
    else:
        sigma2 = np.full(B, float(noise_std) ** 2)
    tau2 = _inlier_threshold(sigma2, chi_inlier, floor)
    score = np.where(valid, np.minimum(e, tau2[:, None, None]), 0.0).sum(-1)   # MSAC
    best = np.argmin(score, axis=1)
    eb = e[np.arange(B), best]
    inlier = pm & (eb < tau2[:, None])
    return inlier, u[np.arange(B), best], sigma2, tau2


def _refit(M, pm, inlier, u_ref, sigma2, tau2, D, chi_inlier, floor, noise_std, n_refits):
    """Up to ``n_refits`` least-squares refits on the inliers, re-estimating the scale from their median."""
    chi_median = chi2_quantiles(0.5, D)
    for _ in range(n_refits):
        u_new, _ = _solve_moment_sums(_weighted_sum(M, inlier), REFIT_RIDGE)
        size = inlier.sum(1)
        u_ref = np.where((size >= 2)[:, None, None], u_new, u_ref)
        eb = moment_residuals(M, u_ref[:, None])[:, 0]
        if noise_std is None:
            med = masked_quantile(eb, inlier, 0.5)
            sigma2 = np.where(size > 2, med / chi_median, sigma2)
            tau2 = _inlier_threshold(sigma2, chi_inlier, floor)
        new = pm & (eb < tau2[:, None])
        new = np.where((new.sum(1) >= 2)[:, None], new, inlier)
        if np.array_equal(new, inlier):                          # a fixed point: further refits repeat it
            break
        inlier = new
    return inlier, u_ref, tau2


def rigid_motion_frames(G, flows, weights) -> np.ndarray:
    """Least-squares relative planar motion per frame of ground-height points: flow = G(p) theta_j (eq. 12).

    ``G``: ``(..., n, m, 2, 3)`` interaction matrices at the points, ``flows``:
    ``(..., n, m, 2)`` their flows, ``weights``: ``(..., n)`` (0/1 is a mask).
    Returns ``theta (..., m, 3)`` = relative (V_x, V_y, Omega_z) per frame
    (eq. 12 with u_f folded in). A tiny ridge (:data:`~omniform_env.numerics.RIDGE`
    times the trace) keeps a near-degenerate (small footprint) fit finite.
    """
    Gm = np.moveaxis(np.asarray(G, dtype=np.float64), -4, -2)            # (..., m, 2, n, 3): matrix products
    wGt = np.swapaxes(Gm * np.asarray(weights, dtype=np.float64)[..., None, None, :, None], -1, -2)
    GtG = np.matmul(wGt, Gm).sum(-3)                                      # (..., m, 3, 3)
    ridge = RIDGE * np.trace(GtG, axis1=-2, axis2=-1)[..., None, None] + TINY
    Fm = np.moveaxis(np.asarray(flows, dtype=np.float64), -3, -1)[..., None]   # (..., m, 2, n, 1)
    Gtf = np.matmul(wGt, Fm)[..., 0].sum(-2)
    return np.linalg.solve(GtG + ridge * np.eye(3), Gtf[..., None])[..., 0]
