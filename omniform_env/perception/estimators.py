"""The paper's estimators: ego-motion (eq. 14), the leader term (eq. 15) and the static-ground consensus.

Pure functions on NumPy arrays. Image points are normalised coordinates of
eq. (1) (see :mod:`omniform_env.geometry.camera`); flows are image velocities in
image units per unit time.
"""

from __future__ import annotations

import numpy as np

from ..geometry.camera import interaction_matrices
from ..numerics import RIDGE, TINY, as_batch, chi2_quantiles, masked_quantile, solve_2x2

__all__ = ["ego_motion", "leader_term", "static_ground_consensus", "rigid_motion_frames", "INLIER_PROBABILITY",
           "SCALE_QUANTILE", "PAIR_RIDGE", "REFIT_RIDGE", "N_REFITS"]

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
"""Least-squares refits on the inliers after the sample consensus."""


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



def static_ground_consensus(pixels, flows, z_ground, mask=None, frame_mask=None, rng=None, *,
                            noise_std=None, n_hypotheses: int = 200, quantile: float = SCALE_QUANTILE):
    """Robust fit of the static-ground flow model, eq. (12) with d = 0: flow_ij = H(p_ij) u_j.

    One unknown ``u_j = (v_f, omega_f)`` per frame (eq. 14), fitted to all
    frames at once by sample consensus over random pairs of points: the
    hypothesis with the lowest ``quantile`` of residuals sets the noise scale
    (least quantile of squares: the background is the largest group, not
    necessarily a majority), the MSAC score picks the hypothesis, three
    least-squares refits on the inliers polish it and re-estimate the scale.
    A point is an inlier when its squared residual over the valid frames is
    below the :data:`INLIER_PROBABILITY` (0.999) chi-square quantile of that scale.

    ``pixels``: ``(..., n, 2)`` or ``(..., n, m, 2)`` (one per frame);
    ``flows``: ``(..., n, m, 2)``; ``mask``: ``(..., n)`` valid points;
    ``frame_mask``: ``(..., m)`` valid frames; ``noise_std``: flow noise per
    component if known. Batched over the leading axes with no loop over them.
    Returns ``(inlier (..., n) bool, u (..., m, 2), tau2 (...))`` where ``tau2``
    is the squared-residual threshold used. With fewer than two valid points or
    no valid frame every valid point is an inlier and ``u`` is zero.
    """
    batch, (n, m), H, f, pm, fm = _consensus_arrays(pixels, flows, z_ground, mask, frame_mask)
    B = H.shape[0]
    D = 2 * fm.sum(1)                                            # residual dof: 2 per valid frame
    count = pm.sum(1)
    if n == 0 or B == 0:
        return pm.reshape(batch + (n,)), np.zeros(batch + (m, 2)), np.zeros(batch)
    rng = np.random.default_rng(rng)
    u = _pair_hypotheses(H, f, pm, count, n_hypotheses, rng)    # (B, T, m, 2)
    e = _hypothesis_residuals(H, f, u)                          # (B, T, n)
    floor = _residual_floor(f, pm, count, D)
    inlier, u_ref, sigma2, tau2 = _msac(e, u, pm, D, floor, noise_std, quantile)
    inlier, u_ref, tau2 = _refit(H, f, pm, inlier, u_ref, sigma2, tau2, D, floor, noise_std)
    degenerate = (count < 2) | (D == 0)
    inlier = np.where(degenerate[:, None], pm, inlier)
    u_ref = np.where(degenerate[:, None, None], 0.0, u_ref)
    return inlier.reshape(batch + (n,)), u_ref.reshape(batch + (m, 2)), tau2.reshape(batch)


def _consensus_arrays(pixels, flows, z_ground, mask, frame_mask):
    """Flatten the batch to ``B`` and build the masked H ``(B, n, m, 2, 2)`` and flows ``(B, n, m, 2)``."""
    f = as_batch(flows, 2, "flows")
    if f.ndim < 3:
        raise ValueError(f"flows must have shape (..., n, m, 2), got {f.shape}")
    batch, (n, m) = f.shape[:-3], f.shape[-3:-1]
    B = int(np.prod(batch, dtype=np.int64))
    f = f.reshape(B, n, m, 2)
    p = as_batch(pixels, 2, "pixels")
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
    H, _ = interaction_matrices(p, z_ground)                     # (B, n, m, 2, 2)
    keep = (pm[:, :, None] & fm[:, None, :]).astype(np.float64)
    H = H * keep[..., None, None]
    f = np.where(keep[..., None] > 0, f, 0.0)
    return batch, (n, m), H, f, pm, fm


def _pair_hypotheses(H, f, pm, count, n_hypotheses, rng) -> np.ndarray:
    """``u (B, T, m, 2)``: eq. (14) per frame through random pairs of distinct valid points."""
    B, n = pm.shape
    T = max(int(n_hypotheses), 1)
    order = np.argsort(~pm, axis=1, kind="stable")               # valid points first
    c = np.maximum(count, 2)[:, None]
    k1 = np.floor(rng.random((B, T)) * c).astype(np.int64)
    k2 = (k1 + 1 + np.floor(rng.random((B, T)) * (c - 1)).astype(np.int64)) % c
    picks = np.minimum(np.stack([k1, k2], -1).reshape(B, 2 * T), n - 1)   # n = 1: a degenerate pair
    pairs = np.take_along_axis(order, picks, 1).reshape(B, T, 2)
    bi = np.arange(B)[:, None, None]
    Hs, Fs = H[bi, pairs], f[bi, pairs]                          # (B, T, 2, m, 2, 2), (B, T, 2, m, 2)
    HtH = np.einsum("btsmki,btsmkj->btmij", Hs, Hs) + PAIR_RIDGE * np.eye(2)
    Htf = np.einsum("btsmki,btsmk->btmi", Hs, Fs)
    return np.linalg.solve(HtH, Htf[..., None])[..., 0]


def _hypothesis_residuals(H, f, u) -> np.ndarray:
    """``e (B, T, n)``: squared residual of every point under every hypothesis, summed over frames."""
    # written out per component: far faster than einsum or small-axis reductions here
    u0, u1 = u[:, :, None, :, 0], u[:, :, None, :, 1]                      # (B, T, 1, m)
    Hx0, Hx1, Hy0, Hy1 = (H[:, None, :, :, i, j] for i in (0, 1) for j in (0, 1))
    rx = f[:, None, :, :, 0] - Hx0 * u0 - Hx1 * u1
    ry = f[:, None, :, :, 1] - Hy0 * u0 - Hy1 * u1
    return (rx * rx + ry * ry).sum(-1)


def _residual_floor(f, pm, count, D) -> np.ndarray:
    """Smallest threshold ``(B,)``: noise-free data leaves round-off only."""
    fsq = np.where(pm, (f ** 2).sum((-1, -2)), 0.0).sum(1)
    flow_scale2 = fsq / np.maximum(count * np.maximum(D, 1), 1)
    return RIDGE * flow_scale2 * D + TINY


def _inlier_threshold(sigma2, D, floor) -> np.ndarray:
    """tau^2: the :data:`INLIER_PROBABILITY` chi-square quantile (D dof) of noise variance ``sigma2``."""
    return np.maximum(sigma2 * chi2_quantiles(INLIER_PROBABILITY, D), floor)


def _msac(e, u, pm, D, floor, noise_std, quantile):
    """Noise scale by least quantile of squares, then the MSAC-best hypothesis and its inliers."""
    B = e.shape[0]
    valid = np.broadcast_to(pm[:, None], e.shape)
    if noise_std is None:
        qe = masked_quantile(e, valid, quantile)                # (B, T)
        sigma2 = qe.min(1) / chi2_quantiles(quantile, D)
    else:
        sigma2 = np.full(B, float(noise_std) ** 2)
    tau2 = _inlier_threshold(sigma2, D, floor)
    score = np.where(valid, np.minimum(e, tau2[:, None, None]), 0.0).sum(-1)   # MSAC
    best = np.argmin(score, axis=1)
    eb = e[np.arange(B), best]
    inlier = pm & (eb < tau2[:, None])
    return inlier, u[np.arange(B), best], sigma2, tau2


def _refit(H, f, pm, inlier, u_ref, sigma2, tau2, D, floor, noise_std):
    """:data:`N_REFITS` least-squares refits on the inliers, re-estimating the scale from their median."""
    for _ in range(N_REFITS):
        w = inlier.astype(np.float64)
        wH = H * w[:, :, None, None, None]
        A = (wH[..., :, None] * H[..., None, :]).sum((1, 3)) + REFIT_RIDGE * np.eye(2)
        u_new = np.linalg.solve(A, (wH * f[..., None]).sum((1, 3))[..., None])[..., 0]
        enough = (inlier.sum(1) >= 2)[:, None, None]
        u_ref = np.where(enough, u_new, u_ref)
        eb = ((f - (H * u_ref[:, None, :, None, :]).sum(-1)) ** 2).sum((-1, -2))
        if noise_std is None:
            med = masked_quantile(eb, inlier, 0.5)
            sigma2 = np.where(inlier.sum(1) > 2, med / chi2_quantiles(0.5, D), sigma2)
            tau2 = _inlier_threshold(sigma2, D, floor)
        new = pm & (eb < tau2[:, None])
        inlier = np.where((new.sum(1) >= 2)[:, None], new, inlier)
    return inlier, u_ref, tau2


def rigid_motion_frames(G, flows, weights) -> np.ndarray:
    """Least-squares relative planar motion per frame of ground-height points: flow = G(p) theta_j (eq. 12).

    ``G``: ``(..., n, m, 2, 3)`` interaction matrices at the points, ``flows``:
    ``(..., n, m, 2)`` their flows, ``weights``: ``(..., n)`` (0/1 is a mask).
    Returns ``theta (..., m, 3)`` = relative (V_x, V_y, Omega_z) per frame
    (eq. 12 with u_f folded in). A tiny ridge (:data:`~omniform_env.numerics.RIDGE`
    times the trace) keeps a near-degenerate (small footprint) fit finite.
    """
    w = np.asarray(weights, dtype=np.float64)[..., None, None, None]
    wG = G * w
    GtG = np.einsum("...nmki,...nmkj->...mij", wG, G)
    ridge = RIDGE * np.trace(GtG, axis1=-2, axis2=-1)[..., None, None] + TINY
    Gtf = np.einsum("...nmki,...nmk->...mi", wG, flows)
    return np.linalg.solve(GtG + ridge * np.eye(3), Gtf[..., None])[..., 0]
