"""Motion segmentation and the paper's estimators (section 2.3, eqs. 3, 4, 14, 15).

Pure functions on NumPy arrays. Image points are normalised coordinates of
eq. (1) (see :mod:`omniform_env.camera`); flows are image velocities in image
units per unit time. A tracked point ``i`` has a pixel ``p_i`` (in the zero-th
frame, or one per frame) and one flow per frame ``j = 1..m``; stacked they form
the optical-flow matrix ``W`` (n x 2m) of eq. (3).

Three segmentation methods are offered (NOTES.md explains why):

``"paper"``
    section 2.3 as written: group the rows of ``W`` by the value of its leading
    left singular vector. Faithful, and wrong in general: the entries of u_1
    vary within the background group.
``"shape_interaction"``
    Costeira-Kanade: the rows of one rigid motion span a <= 5-dimensional
    subspace, so ``Q = U_r U_r^T`` is block diagonal up to a permutation; ``r``
    is estimated against the noise level and ``Q**2`` (entrywise) is clustered
    spectrally (normalised affinity, eigengap for the number of motions).
``"ego_consensus"``
    uses what the follower knows: the ground-plane constraint. Static floor
    points obey ``flow_ij = H(p_i) u_j`` (eq. 12 with d = 0, i.e. eq. 14) for one
    unknown ``u_j = (v_f, omega_f)`` per frame; ``u_j`` is fitted robustly
    (random sample consensus) and the points it does not explain are grouped
    into independent motions by image proximity and flow consistency.
"""

from __future__ import annotations

import math

import numpy as np

from .camera import as_batch, interaction_matrices

__all__ = [
    "SEGMENTATION_METHODS",
    "flow_matrix",
    "matrix_flows",
    "segment_motions",
    "ego_motion",
    "static_ground_consensus",
    "leader_term",
    "misclassification_rate",
]

SEGMENTATION_METHODS = ("paper", "shape_interaction", "ego_consensus")


# ----------------------------------------------------------------------------- W of eq. (3)


def flow_matrix(flows) -> np.ndarray:
    """Eq. (3): the optical-flow matrix W from tracked flows.

    ``flows``: ``(..., n, m, 2)``, flow ``(x'_ij, y'_ij)`` of point ``i`` in frame
    ``j``. Returns ``(..., n, 2m)`` with row ``i`` equal to
    ``[x'_i1, y'_i1, ..., x'_im, y'_im]``.

    >>> flow_matrix(np.arange(8.0).reshape(2, 2, 2)).tolist()
    [[0.0, 1.0, 2.0, 3.0], [4.0, 5.0, 6.0, 7.0]]
    """
    f = as_batch(flows, 2, "flows")
    if f.ndim < 3:
        raise ValueError(f"flows must have shape (..., n, m, 2), got {f.shape}")
    return f.reshape(f.shape[:-2] + (2 * f.shape[-2],))


def matrix_flows(W) -> np.ndarray:
    """Inverse of :func:`flow_matrix`: ``(..., n, 2m)`` -> ``(..., n, m, 2)``."""
    w = np.asarray(W, dtype=np.float64)
    if w.ndim < 2 or w.shape[-1] % 2:
        raise ValueError(f"W must have shape (..., n, 2m), got {w.shape}")
    return w.reshape(w.shape[:-1] + (w.shape[-1] // 2, 2))


# ----------------------------------------------------------------------------- eqs. (14), (15)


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

    >>> from omniform_env.camera import interaction_matrices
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
    det = HtH[..., 0, 0] * HtH[..., 1, 1] - HtH[..., 0, 1] * HtH[..., 1, 0]
    scale = np.einsum("...ii->...", HtH) ** 2
    ok = np.abs(det) > 1e-14 * np.maximum(scale, 1e-300)
    # 2 x 2 inverse written out: batched, and NaN instead of an exception where singular
    safe = np.where(ok, det, 1.0)
    u0 = (HtH[..., 1, 1] * Htf[..., 0] - HtH[..., 0, 1] * Htf[..., 1]) / safe
    u1 = (HtH[..., 0, 0] * Htf[..., 1] - HtH[..., 1, 0] * Htf[..., 0]) / safe
    u = np.stack([u0, u1], axis=-1)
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

    >>> from omniform_env.camera import interaction_matrices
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


# ----------------------------------------------------------------------------- helpers


def _normal_quantile(p: float) -> float:
    """Inverse standard normal CDF by bisection on math.erf (no scipy)."""
    lo, hi = -10.0, 10.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if 0.5 * (1.0 + math.erf(mid / math.sqrt(2.0))) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _chi2_quantile(p: float, dof: int) -> float:
    """Wilson-Hilferty approximation of the chi-square quantile (relative error < 1% for dof >= 2)."""
    a = 2.0 / (9.0 * dof)
    return dof * (1.0 - a + _normal_quantile(p) * math.sqrt(a)) ** 3


def _relabel_background_first(labels: np.ndarray) -> np.ndarray:
    """Relabel so that 0 is the largest group, then by decreasing size (ties: first appearance)."""
    if labels.size == 0:
        return labels.astype(np.int64)
    uniq, inverse, counts = np.unique(labels, return_inverse=True, return_counts=True)
    first = np.full(uniq.size, labels.size)
    np.minimum.at(first, inverse, np.arange(labels.size))
    order = np.lexsort((first, -counts))
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return rank[inverse].astype(np.int64)


def _kmeans(X: np.ndarray, k: int, rng: np.random.Generator, n_init: int = 8,
            iters: int = 50) -> np.ndarray:
    """Lloyd's k-means with k-means++ seeding, best of ``n_init``; returns labels (n,)."""
    n = X.shape[0]
    k = min(k, n)
    best, best_cost = np.zeros(n, dtype=np.int64), np.inf
    for _ in range(n_init):
        centres = [X[rng.integers(n)]]
        for _ in range(1, k):
            d2 = np.min(((X[:, None, :] - np.asarray(centres)[None]) ** 2).sum(-1), axis=1)
            prob = d2 / d2.sum() if d2.sum() > 0 else np.full(n, 1.0 / n)
            centres.append(X[rng.choice(n, p=prob)])
        C = np.asarray(centres)
        for _ in range(iters):
            d2 = ((X[:, None, :] - C[None]) ** 2).sum(-1)
            lab = d2.argmin(1)
            onehot = np.eye(k)[lab]
            counts = onehot.sum(0)
            newC = np.where(counts[:, None] > 0, onehot.T @ X / np.maximum(counts, 1)[:, None], C)
            if np.allclose(newC, C):
                break
            C = newC
        cost = ((X - C[lab]) ** 2).sum()
        if cost < best_cost:
            best, best_cost = lab, cost
    return best


def _noise_std_from_singular_values(s: np.ndarray, n: int, D: int) -> float:
    """sigma from the smallest singular value: an n x D Gaussian noise matrix has s_min ~ sigma (sqrt n - sqrt D).

    An overestimate when W has full column rank (then no direction is pure noise).
    """
    return float(s[-1] / max(math.sqrt(n) - math.sqrt(D), 1.0))


def _noise_rank(s: np.ndarray, n: int, D: int, noise_std) -> int:
    """Number of singular values above the noise edge sigma (sqrt n + sqrt D) (Marchenko-Pastur), x 1.1."""
    sigma = _noise_std_from_singular_values(s, n, D) if noise_std is None else float(noise_std)
    tau = max(1.1 * sigma * (math.sqrt(n) + math.sqrt(D)), 1e-10 * s[0])
    return max(int((s > tau).sum()), 1)


# ----------------------------------------------------------------------------- segmentation


def _segment_paper(W, n_motions, noise_std, rng, max_motions):
    """Section 2.3 verbatim: 1-D grouping of the entries of the leading left singular vector."""
    n, D = W.shape
    U, s, _ = np.linalg.svd(W, full_matrices=False)
    u1 = U[:, 0] * np.sign(U[np.argmax(np.abs(U[:, 0])), 0])
    if n_motions is None:
        # "the same value for pixels of the same motion": split where sorted values jump by
        # more than the first-order noise of an entry of u_1 (sigma / s_1), six times over.
        sigma = _noise_std_from_singular_values(s, n, D) if noise_std is None else float(noise_std)
        tol = max(6.0 * sigma / max(s[0], 1e-300), 1e-9 * (u1.max() - u1.min()), 1e-300)
        order = np.argsort(u1)
        gaps = np.diff(u1[order])
        # at most max_motions groups: cut at the largest jumps among those above tolerance
        n_cut = min(int((gaps > tol).sum()), max_motions - 1)
        cuts = np.zeros(n - 1, dtype=bool)
        cuts[np.argsort(-gaps, kind="stable")[:n_cut]] = True
        labels = np.empty(n, dtype=np.int64)
        labels[order] = np.concatenate([[0], np.cumsum(cuts)])
        return labels
    return _kmeans(u1[:, None], n_motions, rng)


_SPECTRAL_THRESHOLD = 0.7


def _segment_shape_interaction(W, n_motions, noise_std, rng, max_motions):
    """Costeira-Kanade: spectral clustering of Q**2, Q = U_r U_r^T, r above the noise edge."""
    n, D = W.shape
    U, s, _ = np.linalg.svd(W, full_matrices=False)
    r = _noise_rank(s, n, D, noise_std)
    Ur = U[:, :r]
    A = (Ur @ Ur.T) ** 2                                         # squared: sharper blocks than |Q|
    deg = A.sum(1)
    dinv = 1.0 / np.sqrt(np.maximum(deg, 1e-12 * max(deg.max(), 1e-300)))
    L = dinv[:, None] * A * dinv[None, :]
    evals, evecs = np.linalg.eigh(L)
    evals, evecs = evals[::-1], evecs[:, ::-1]
    if n_motions is None:
        # eigenvalues near 1 count near-disconnected blocks; on synthetic scenes a single motion's
        # second eigenvalue stays below ~0.65 and a real extra motion's lies above ~0.7
        k = int(min((evals >= _SPECTRAL_THRESHOLD).sum(), max_motions, n))
    else:
        k = n_motions
    if k <= 1:
        return np.zeros(n, dtype=np.int64)
    X = evecs[:, :k]
    X = X / np.maximum(np.linalg.norm(X, axis=1, keepdims=True), 1e-12)
    return _kmeans(X, k, rng)


def _connected_components(adj: np.ndarray) -> np.ndarray:
    """Component labels of a symmetric boolean adjacency matrix by min-label propagation."""
    n = adj.shape[0]
    labels = np.arange(n)
    big = n + 1
    adj = adj | np.eye(n, dtype=bool)
    while True:
        new = np.where(adj, labels[None, :], big).min(1)
        new = new[new]                                             # pointer jumping
        if np.array_equal(new, labels):
            return labels
        labels = new


def _chi2_quantiles(p: float, dof: np.ndarray) -> np.ndarray:
    """:func:`_chi2_quantile` over an array of degrees of freedom (>= 1)."""
    d = np.maximum(np.asarray(dof, dtype=np.float64), 1.0)
    a = 2.0 / (9.0 * d)
    return d * np.maximum(1.0 - a + _normal_quantile(p) * np.sqrt(a), 0.0) ** 3


def _masked_quantile(values: np.ndarray, mask: np.ndarray, q: float) -> np.ndarray:
    """q-quantile (lower) along the last axis over the entries where ``mask``; +inf where none."""
    v = np.sort(np.where(mask, values, np.inf), axis=-1)
    count = mask.sum(-1)
    k = np.clip(np.floor(q * (count - 1)).astype(np.int64), 0, values.shape[-1] - 1)
    out = np.take_along_axis(v, k[..., None], axis=-1)[..., 0]
    return np.where(count > 0, out, np.inf)


def static_ground_consensus(pixels, flows, z_ground, mask=None, frame_mask=None, rng=None, *,
                            noise_std=None, n_hypotheses: int = 200, quantile: float = 0.25):
    """Robust fit of the static-ground flow model, eq. (12) with d = 0: flow_ij = H(p_ij) u_j.

    One unknown ``u_j = (v_f, omega_f)`` per frame (eq. 14), fitted to all
    frames at once by sample consensus over random pairs of points: the
    hypothesis with the lowest ``quantile`` of residuals sets the noise scale
    (least quantile of squares: the background is the largest group, not
    necessarily a majority), the MSAC score picks the hypothesis, three
    least-squares refits on the inliers polish it and re-estimate the scale.
    A point is an inlier when its squared residual over the valid frames is
    below the 0.999 chi-square quantile of that scale.

    ``pixels``: ``(..., n, 2)`` or ``(..., n, m, 2)`` (one per frame);
    ``flows``: ``(..., n, m, 2)``; ``mask``: ``(..., n)`` valid points;
    ``frame_mask``: ``(..., m)`` valid frames; ``noise_std``: flow noise per
    component if known. Batched over the leading axes with no loop over them.
    Returns ``(inlier (..., n) bool, u (..., m, 2), tau2 (...))`` where ``tau2``
    is the squared-residual threshold used. With fewer than two valid points or
    no valid frame every valid point is an inlier and ``u`` is zero.
    """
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
    rng = np.random.default_rng(rng)
    H, _ = interaction_matrices(p, z_ground)                     # (B, n, m, 2, 2)
    keep = (pm[:, :, None] & fm[:, None, :]).astype(np.float64)
    H = H * keep[..., None, None]
    f = np.where(keep[..., None] > 0, f, 0.0)
    D = 2 * fm.sum(1)
    count = pm.sum(1)
    if n == 0 or B == 0:
        return pm.reshape(batch + (n,)), np.zeros(batch + (m, 2)), np.zeros(batch)

    # hypotheses from random pairs of valid points: (B, T, 2) indices
    T = max(int(n_hypotheses), 1)
    order = np.argsort(~pm, axis=1, kind="stable")               # valid points first
    c = np.maximum(count, 2)[:, None]
    k1 = np.floor(rng.random((B, T)) * c).astype(np.int64)
    k2 = (k1 + 1 + np.floor(rng.random((B, T)) * (c - 1)).astype(np.int64)) % c
    picks = np.minimum(np.stack([k1, k2], -1).reshape(B, 2 * T), n - 1)   # n = 1: a degenerate pair
    pairs = np.take_along_axis(order, picks, 1).reshape(B, T, 2)
    bi = np.arange(B)[:, None, None]
    Hs, Fs = H[bi, pairs], f[bi, pairs]                          # (B, T, 2, m, 2, 2), (B, T, 2, m, 2)
    HtH = np.einsum("btsmki,btsmkj->btmij", Hs, Hs) + 1e-12 * np.eye(2)
    Htf = np.einsum("btsmki,btsmk->btmi", Hs, Fs)
    u = np.linalg.solve(HtH, Htf[..., None])[..., 0]             # (B, T, m, 2)
    # written out per component: far faster than einsum or small-axis reductions here
    u0, u1 = u[:, :, None, :, 0], u[:, :, None, :, 1]                      # (B, T, 1, m)
    Hx0, Hx1, Hy0, Hy1 = (H[:, None, :, :, i, j] for i in (0, 1) for j in (0, 1))
    rx = f[:, None, :, :, 0] - Hx0 * u0 - Hx1 * u1
    ry = f[:, None, :, :, 1] - Hy0 * u0 - Hy1 * u1
    e = (rx * rx + ry * ry).sum(-1)                                          # (B, T, n)

    fsq = np.where(pm, (f ** 2).sum((-1, -2)), 0.0).sum(1)
    flow_scale2 = fsq / np.maximum(count * np.maximum(D, 1), 1)
    floor = 1e-12 * flow_scale2 * D + 1e-300                     # noise-free data: round-off only
    valid = np.broadcast_to(pm[:, None], e.shape)
    if noise_std is None:
        qe = _masked_quantile(e, valid, quantile)                # (B, T)
        sigma2 = qe.min(1) / _chi2_quantiles(quantile, D)
    else:
        sigma2 = np.full(B, float(noise_std) ** 2)
    tau2 = np.maximum(sigma2 * _chi2_quantiles(0.999, D), floor)
    score = np.where(valid, np.minimum(e, tau2[:, None, None]), 0.0).sum(-1)   # MSAC
    best = np.argmin(score, axis=1)
    eb = e[np.arange(B), best]
    inlier = pm & (eb < tau2[:, None])
    u_ref = u[np.arange(B), best]
    for _ in range(3):                                           # refit on the inliers, re-estimate scale
        w = inlier.astype(np.float64)
        wH = H * w[:, :, None, None, None]
        A = (wH[..., :, None] * H[..., None, :]).sum((1, 3)) + 1e-15 * np.eye(2)
        u_new = np.linalg.solve(A, (wH * f[..., None]).sum((1, 3))[..., None])[..., 0]
        enough = (inlier.sum(1) >= 2)[:, None, None]
        u_ref = np.where(enough, u_new, u_ref)
        eb = ((f - (H * u_ref[:, None, :, None, :]).sum(-1)) ** 2).sum((-1, -2))
        if noise_std is None:
            med = _masked_quantile(eb, inlier, 0.5)
            sigma2 = np.where(inlier.sum(1) > 2, med / _chi2_quantiles(0.5, D), sigma2)
            tau2 = np.maximum(sigma2 * _chi2_quantiles(0.999, D), floor)
        new = pm & (eb < tau2[:, None])
        inlier = np.where((new.sum(1) >= 2)[:, None], new, inlier)
    degenerate = (count < 2) | (D == 0)
    inlier = np.where(degenerate[:, None], pm, inlier)
    u_ref = np.where(degenerate[:, None, None], 0.0, u_ref)
    return inlier.reshape(batch + (n,)), u_ref.reshape(batch + (m, 2)), tau2.reshape(batch)


def _segment_ego_consensus(F, pixels, z_ground, n_motions, noise_std, rng, n_hypotheses,
                           min_group_size, proximity):
    """Robust static-ground fit (eq. 14 per frame), then proximity + flow-consistency grouping."""
    n, m, _ = F.shape
    labels = np.zeros(n, dtype=np.int64)
    if n < 2 or not np.any(F):
        return labels
    inlier, _, tau2 = static_ground_consensus(pixels, F, z_ground, rng=rng, noise_std=noise_std,
                                              n_hypotheses=n_hypotheses)
    tau2 = float(tau2)
    out = np.flatnonzero(~inlier)
    if out.size == 0:
        return labels

    # group the unexplained points: image proximity proposes groups (a footprint is compact),
    # flow consistency checks them: one rigid planar motion per frame, flow = G(p) theta_j
    # (eq. 12 with u_f folded into theta_j = relative (V_x, V_y, Omega_z)), must explain a group
    P = pixels if pixels.ndim == 2 else pixels[:, 0]
    _, G = interaction_matrices(pixels, z_ground)
    G = np.broadcast_to(G if G.ndim == 4 else G[:, None], (n, m, 2, 3))
    dist = np.linalg.norm(P[out][:, None] - P[out][None], axis=-1)
    if proximity is None:
        # 2.5 x the median distance to the 3rd nearest unexplained point: bridges the gaps of a
        # sparsely sampled footprint, rarely two robots (and those are split by motion below)
        kth = np.sort(dist, axis=1)[:, min(3, out.size - 1)]
        eps = 2.5 * float(np.median(kth)) if out.size > 1 else 0.0
    else:
        eps = float(proximity)
    comp = _connected_components(dist <= eps)
    pending = [out[comp == c] for c in np.unique(comp)]
    groups = []
    for _ in range(4 * out.size):                                 # each pass settles or shrinks a candidate
        if not pending:
            break
        idx = pending.pop()
        if idx.size < min_group_size:
            continue                                              # too small: background outliers
        ok = _rigid_consensus(G[idx], F[idx], tau2, rng, n_hypotheses)
        if ok.sum() >= min_group_size:
            groups.append(idx[ok])
        rest = idx[~ok]
        if rest.size >= min_group_size and rest.size < idx.size:
            d = np.linalg.norm(P[rest][:, None] - P[rest][None], axis=-1)
            c = _connected_components(d <= eps)
            pending.extend(rest[c == k] for k in np.unique(c))
    groups.sort(key=lambda g: -g.size)
    static = np.setdiff1d(np.arange(n), out)
    if groups and static.size:
        # one rigid motion explaining a group and the static consensus alike (every point on one
        # robot: the static "inliers" were chance fits): they are one motion, the background
        kept = []
        for g in groups:
            both = np.concatenate([static, g])
            theta = _rigid_motion_frames(G[both], F[both], np.ones(both.size, dtype=bool))
            fit = ((F[both] - np.einsum("nmij,mj->nmi", G[both], theta)) ** 2).sum((-1, -2)) < tau2
            if not (fit[:static.size].mean() >= 0.9 and fit[static.size:].mean() >= 0.9):
                kept.append(g)
        groups = kept
    if n_motions is not None:
        groups = groups[:max(n_motions - 1, 0)]
    for k, g in enumerate(groups):
        labels[g] = k + 1
    return labels


def _rigid_consensus(G, F, tau2, rng, n_hypotheses) -> np.ndarray:
    """Inliers (n,) of the one rigid planar motion that explains most of a candidate group.

    All points first; if some do not fit, sample consensus over random triples.
    """
    n = F.shape[0]
    ok = np.ones(n, dtype=bool)
    theta = _rigid_motion_frames(G, F, ok)
    e = ((F - np.einsum("nmij,mj->nmi", G, theta)) ** 2).sum((-1, -2))
    if (e < tau2).all() or n < 4:
        return e < tau2
    T = max(int(n_hypotheses) // 4, 8)
    triples = np.stack([rng.choice(n, size=3, replace=False) for _ in range(T)])
    mask = np.zeros((T, n))
    np.put_along_axis(mask, triples, 1.0, axis=1)
    GtG = np.einsum("tn,nmki,nmkj->tmij", mask, G, G)
    ridge = 1e-12 * np.einsum("tmii->tm", GtG)[..., None, None] + 1e-300
    Gtf = np.einsum("tn,nmki,nmk->tmi", mask, G, F)
    theta = np.linalg.solve(GtG + ridge * np.eye(3), Gtf[..., None])[..., 0]
    e = ((F[None] - np.einsum("nmij,tmj->tnmi", G, theta)) ** 2).sum((-1, -2))
    ok = e[np.argmax((e < tau2).sum(1))] < tau2
    for _ in range(2):                                            # polish on the consensus set
        if ok.sum() < 3:
            break
        theta = _rigid_motion_frames(G, F, ok)
        ok = ((F - np.einsum("nmij,mj->nmi", G, theta)) ** 2).sum((-1, -2)) < tau2
    return ok


def _rigid_motion_frames(G: np.ndarray, F: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Least-squares relative planar motion theta_j (m, 3) of ground-height points: flow = G(p) theta_j.

    A tiny ridge keeps a near-degenerate (small footprint) fit finite.
    """
    w = mask.astype(np.float64)
    GtG = np.einsum("n,nmki,nmkj->mij", w, G, G)
    ridge = 1e-12 * np.einsum("mii->m", GtG)[:, None, None] + 1e-300
    Gtf = np.einsum("n,nmki,nmk->mi", w, G, F)
    return np.linalg.solve(GtG + ridge * np.eye(3), Gtf[..., None])[..., 0]


def segment_motions(W, n_motions=None, method: str = "shape_interaction", pixels=None,
                    z_ground=-1.0, rng=None, *, noise_std=None, max_motions: int = 6,
                    n_hypotheses: int = 200, min_group_size: int = 3,
                    proximity=None) -> np.ndarray:
    """Multibody motion segmentation of the optical-flow matrix (section 2.3, eq. 4).

    ``W``: ``(n, 2m)`` from :func:`flow_matrix`. ``n_motions``: number of
    independent motions k including the background, or ``None`` to estimate it
    (at most ``max_motions``). ``method``: one of :data:`SEGMENTATION_METHODS`
    (module docstring). ``pixels``: ``(n, 2)`` (zero-th frame) or ``(n, m, 2)``
    (one per frame), and ``z_ground < 0``: needed by ``"ego_consensus"`` only.
    ``rng``: seed or :class:`numpy.random.Generator` for the random parts
    (k-means seeding, sample consensus). ``noise_std``: the flow noise per
    component if known; otherwise estimated from the data.

    ``"ego_consensus"`` options: ``n_hypotheses`` random pairs of points,
    ``min_group_size`` (smaller clusters of unexplained points are taken as
    background outliers), ``proximity`` (image distance that links two points of
    one robot; default three times the median nearest-neighbour distance of the
    unexplained points). With ``n_motions`` given it returns at most that many
    groups (fewer when fewer robots are found).

    Returns int labels ``(n,)``; label 0 is the background, i.e. the largest
    group (``"ego_consensus"``: the points explained by the static-ground
    model), the others follow by decreasing size.

    >>> rng = np.random.default_rng(0)
    >>> W = np.concatenate([np.tile([1.0, 0, 0, 0], (6, 1)), np.tile([0, 0, 1.0, 0], (3, 1))])
    >>> segment_motions(W, 2, method="shape_interaction", rng=rng).tolist()
    [0, 0, 0, 0, 0, 0, 1, 1, 1]
    """
    if method not in SEGMENTATION_METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {SEGMENTATION_METHODS}")
    w = np.asarray(W, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] % 2 or w.shape[1] == 0:
        raise ValueError(f"W must have shape (n, 2m), got {w.shape}")
    if n_motions is not None and (int(n_motions) != n_motions or n_motions < 1):
        raise ValueError(f"n_motions must be a positive integer or None, got {n_motions!r}")
    if not np.all(np.isfinite(w)):
        raise ValueError("W must be finite")
    n = w.shape[0]
    rng = np.random.default_rng(rng)
    if n < 2 or n_motions == 1 or not np.any(w):
        return np.zeros(n, dtype=np.int64)
    if method == "paper":
        labels = _segment_paper(w, n_motions, noise_std, rng, max_motions)
    elif method == "shape_interaction":
        labels = _segment_shape_interaction(w, n_motions, noise_std, rng, max_motions)
    else:
        if pixels is None:
            raise ValueError('method "ego_consensus" needs pixels (n, 2) or (n, m, 2)')
        p = as_batch(pixels, 2, "pixels")
        m = w.shape[1] // 2
        if p.shape not in ((n, 2), (n, m, 2)):
            raise ValueError(f"pixels must have shape ({n}, 2) or ({n}, {m}, 2), got {p.shape}")
        labels = _segment_ego_consensus(matrix_flows(w), p, z_ground, n_motions, noise_std, rng,
                                        n_hypotheses, min_group_size, proximity)
        # background keeps label 0 by construction (it is the consensus), others by size
        rest = labels > 0
        if rest.any():
            labels[rest] = _relabel_background_first(labels[rest]) + 1
        return labels
    return _relabel_background_first(labels)


# ----------------------------------------------------------------------------- evaluation


def misclassification_rate(true_labels, labels) -> float:
    """Fraction of points misclassified under the best one-to-one matching of labels.

    Exact: dynamic programming over subsets of the true labels (fine for up to
    ~12 true groups); unmatched predicted groups count as errors.

    >>> round(misclassification_rate([0, 0, 1, 1, 2], [5, 5, 3, 3, 3]), 9)
    0.2
    """
    t = np.asarray(true_labels).ravel()
    p = np.asarray(labels).ravel()
    if t.shape != p.shape:
        raise ValueError(f"label arrays differ in shape: {t.shape} vs {p.shape}")
    if t.size == 0:
        return 0.0
    tu, ti = np.unique(t, return_inverse=True)
    pu, pi = np.unique(p, return_inverse=True)
    C = np.zeros((tu.size, pu.size), dtype=np.int64)
    np.add.at(C, (ti, pi), 1)
    kt = tu.size
    if kt > 12:
        raise ValueError("misclassification_rate supports at most 12 true groups")
    best = np.full(1 << kt, -1, dtype=np.int64)                   # best[mask]: matches using true set mask
    best[0] = 0
    for j in range(pu.size):                                      # each predicted group matches <= 1 true group
        new = best.copy()
        for a in range(kt):
            bit = 1 << a
            src = np.flatnonzero((best >= 0) & ((np.arange(1 << kt) & bit) == 0))
            cand = best[src] + C[a, j]
            np.maximum.at(new, src | bit, cand)
        best = new
    return float(1.0 - best.max() / t.size)
