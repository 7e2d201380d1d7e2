"""Multibody motion segmentation (section 2.3, eqs. 3, 4) and its metric.

Pure functions on NumPy arrays. Image points are normalised coordinates of
eq. (1) (see :mod:`omniform_env.geometry.camera`); flows are image velocities in image
units per unit time. A tracked point ``i`` has a pixel ``p_i`` (in the zero-th
frame, or one per frame) and one flow per frame ``j = 1..m``; stacked they form
the optical-flow matrix ``W`` (n x 2m) of eq. (3).

Three segmentation methods are offered (``docs/paper.md`` explains why):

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

from ..geometry.camera import interaction_matrices
from ..numerics import RIDGE, TINY, as_batch, connected_components
from .estimators import rigid_motion_frames, static_ground_consensus

__all__ = [
    "SEGMENTATION_METHODS",
    "flow_matrix",
    "matrix_flows",
    "segment_motions",
    "misclassification_rate",
    "LINK_FACTOR",
    "LINK_NEIGHBOUR",
]

SEGMENTATION_METHODS = ("paper", "shape_interaction", "ego_consensus")

LINK_FACTOR = 2.5
"""Proximity grouping links two unexplained points closer than this multiple of the median
distance of those points to their :data:`LINK_NEIGHBOUR`-th nearest one: it bridges the gaps of
a sparsely sampled footprint, rarely two robots (and those are split by motion afterwards)."""
LINK_NEIGHBOUR = 3
"""Which nearest neighbour (1 = the nearest) sets the link length."""
PAPER_SPLIT_SIGMAS = 6.0
"""``"paper"``: sorted entries of u_1 are split where they jump by this many first-order noise levels."""
SHARED_MOTION_FIT = 0.9
"""A group and the static consensus are one motion when one rigid fit explains this fraction of each."""
NOISE_EDGE_MARGIN = 1.1
"""Singular values count as signal above this multiple of the Marchenko-Pastur noise edge."""
RANK_FLOOR = 1e-10
"""... and above this fraction of the largest one (noise-free data)."""
SPLIT_FLOOR = 1e-9
"""``"paper"``: the split tolerance is at least this fraction of the spread of u_1 (noise-free data)."""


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


# ----------------------------------------------------------------------------- helpers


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
    """Singular values above :data:`NOISE_EDGE_MARGIN` x the Marchenko-Pastur noise edge sigma (sqrt n + sqrt D)."""
    sigma = _noise_std_from_singular_values(s, n, D) if noise_std is None else float(noise_std)
    tau = max(NOISE_EDGE_MARGIN * sigma * (math.sqrt(n) + math.sqrt(D)), RANK_FLOOR * s[0])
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
        tol = max(PAPER_SPLIT_SIGMAS * sigma / max(s[0], TINY), SPLIT_FLOOR * (u1.max() - u1.min()), TINY)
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
    dinv = 1.0 / np.sqrt(np.maximum(deg, RIDGE * max(deg.max(), TINY)))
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
    X = X / np.maximum(np.linalg.norm(X, axis=1, keepdims=True), RIDGE)     # rows of unit vectors: 1e-12 is zero
    return _kmeans(X, k, rng)


def _segment_ego_consensus(flows, pixels, z_ground, n_motions, noise_std, rng, n_hypotheses,
                           min_group_size, proximity):
    """Robust static-ground fit (eq. 14 per frame), then proximity + flow-consistency grouping."""
    n, m, _ = flows.shape
    labels = np.zeros(n, dtype=np.int64)
    if n < 2 or not np.any(flows):
        return labels
    inlier, _, tau2 = static_ground_consensus(pixels, flows, z_ground, rng=rng, noise_std=noise_std,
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
        kth = np.sort(dist, axis=1)[:, min(LINK_NEIGHBOUR, out.size - 1)]      # column 0: the point itself
        eps = LINK_FACTOR * float(np.median(kth)) if out.size > 1 else 0.0
    else:
        eps = float(proximity)
    comp = connected_components(dist <= eps)
    pending = [out[comp == c] for c in np.unique(comp)]
    groups = []
    for _ in range(4 * out.size):                                 # each pass settles or shrinks a candidate
        if not pending:
            break
        idx = pending.pop()
        if idx.size < min_group_size:
            continue                                              # too small: background outliers
        ok = _rigid_consensus(G[idx], flows[idx], tau2, rng, n_hypotheses)
        if ok.sum() >= min_group_size:
            groups.append(idx[ok])
        rest = idx[~ok]
        if rest.size >= min_group_size and rest.size < idx.size:
            d = np.linalg.norm(P[rest][:, None] - P[rest][None], axis=-1)
            c = connected_components(d <= eps)
            pending.extend(rest[c == k] for k in np.unique(c))
    groups.sort(key=lambda g: -g.size)
    static = np.setdiff1d(np.arange(n), out)
    if groups and static.size:
        # one rigid motion explaining a group and the static consensus alike (every point on one
        # robot: the static "inliers" were chance fits): they are one motion, the background
        kept = []
        for g in groups:
            both = np.concatenate([static, g])
            theta = rigid_motion_frames(G[both], flows[both], np.ones(both.size, dtype=bool))
            fit = ((flows[both] - np.einsum("nmij,mj->nmi", G[both], theta)) ** 2).sum((-1, -2)) < tau2
            if not (fit[:static.size].mean() >= SHARED_MOTION_FIT and fit[static.size:].mean() >= SHARED_MOTION_FIT):
                kept.append(g)
        groups = kept
    if n_motions is not None:
        groups = groups[:max(n_motions - 1, 0)]
    for k, g in enumerate(groups):
        labels[g] = k + 1
    return labels


def _rigid_consensus(G, flows, tau2, rng, n_hypotheses) -> np.ndarray:
    """Inliers (n,) of the one rigid planar motion that explains most of a candidate group.

    All points first; if some do not fit, sample consensus over random triples.
    """
    n = flows.shape[0]
    ok = np.ones(n, dtype=bool)
    theta = rigid_motion_frames(G, flows, ok)
    e = ((flows - np.einsum("nmij,mj->nmi", G, theta)) ** 2).sum((-1, -2))
    if (e < tau2).all() or n < 4:
        return e < tau2
    T = max(int(n_hypotheses) // 4, 8)
    triples = np.stack([rng.choice(n, size=3, replace=False) for _ in range(T)])
    mask = np.zeros((T, n))
    np.put_along_axis(mask, triples, 1.0, axis=1)
    GtG = np.einsum("tn,nmki,nmkj->tmij", mask, G, G)
    ridge = RIDGE * np.einsum("tmii->tm", GtG)[..., None, None] + TINY
    Gtf = np.einsum("tn,nmki,nmk->tmi", mask, G, flows)
    theta = np.linalg.solve(GtG + ridge * np.eye(3), Gtf[..., None])[..., 0]
    e = ((flows[None] - np.einsum("nmij,tmj->tnmi", G, theta)) ** 2).sum((-1, -2))
    ok = e[np.argmax((e < tau2).sum(1))] < tau2
    for _ in range(2):                                            # polish on the consensus set
        if ok.sum() < 3:
            break
        theta = rigid_motion_frames(G, flows, ok)
        ok = ((flows - np.einsum("nmij,mj->nmi", G, theta)) ** 2).sum((-1, -2)) < tau2
    return ok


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
    one robot; default :data:`LINK_FACTOR` = 2.5 times the median, over the
    unexplained points, of the distance to their :data:`LINK_NEIGHBOUR`-th = 3rd
    nearest unexplained point). With ``n_motions`` given it returns at most that many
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
