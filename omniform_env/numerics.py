"""Shared numeric helpers and named tolerances: the bottom layer, imported by every other.

Everything here is a pure function on NumPy arrays, batched over leading axes.
The tolerances are named once so that a reader can find every place a number
like ``1e-12`` means the same thing.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = [
    "norm2",
    "RIDGE",
    "TINY",
    "as_batch",
    "reshape_view",
    "as_float_batch",
    "solve_2x2",
    "masked_quantile",
    "connected_components",
    "normal_quantile",
    "chi2_quantiles",
]

RIDGE = 1e-12
"""Relative ridge added to a normal matrix (times its trace) so that a degenerate fit stays finite."""
TINY = 1e-300
"""Absolute floor that keeps a division or a ridge non-zero on all-zero data."""


def as_batch(array, last_dim: int | tuple[int, ...], name: str) -> np.ndarray:
    """Return ``array`` as float64 after checking that its last axis has ``last_dim`` entries.

    The one shape check of the package: raises ``ValueError`` naming ``name``.
    ``last_dim`` may be a tuple of allowed sizes.

    >>> as_batch([1, 2, 3], 3, "points").shape
    (3,)
    >>> as_batch([1, 2], (2, 3), "xy").shape
    (2,)
    """
    arr = np.asarray(array, dtype=np.float64)
    allowed = (last_dim,) if isinstance(last_dim, int) else tuple(last_dim)
    if arr.ndim == 0 or arr.shape[-1] not in allowed:
        want = " or ".join(str(d) for d in allowed)
        raise ValueError(f"{name} must have shape (..., {want}), got {arr.shape}")
    return arr


def as_float_batch(array, last_dim: int | tuple[int, ...], name: str) -> np.ndarray:
    """:func:`as_batch`, but float32 input stays float32 (anything else becomes float64).

    For callers that choose their working precision by their input's.

    >>> as_float_batch(np.zeros(2, np.float32), 2, "xy").dtype, as_float_batch([1, 2], 2, "xy").dtype
    (dtype('float32'), dtype('float64'))
    """
    arr = np.asarray(array)
    if arr.dtype != np.float32:
        return as_batch(arr, last_dim, name)
    allowed = (last_dim,) if isinstance(last_dim, int) else tuple(last_dim)
    if arr.ndim == 0 or arr.shape[-1] not in allowed:
        as_batch(arr, last_dim, name)                             # raises the one error message
    return arr


def reshape_view(array: np.ndarray, shape) -> np.ndarray:
    """``array`` reshaped to ``shape`` as a view (writes go to ``array``); ``ValueError`` if that needs a copy.

    ``np.reshape(..., copy=False)`` says the same from NumPy 2.1 on; this works on every supported NumPy.

    >>> a = np.zeros((2, 6)); reshape_view(a[:, 2:], (2, 2, 2))[0, 0, 0] = 1.0; float(a[0, 2])
    1.0
    """
    view = np.reshape(array, shape)
    if view.size and not np.may_share_memory(view, array):
        raise ValueError(f"cannot reshape an array of shape {np.shape(array)} to {shape} without a copy")
    return view


def solve_2x2(A: np.ndarray, b: np.ndarray, det_floor=None) -> tuple[np.ndarray, np.ndarray]:
    """Batched ``A x = b`` for 2 x 2 ``A (..., 2, 2)`` and ``b (..., 2)`` through the adjugate.

    Written out because ``numpy.linalg.solve`` on millions of 2 x 2 systems is
    far slower and raises on a singular one. Returns ``(x (..., 2), det (...))``.
    With ``det_floor`` the determinant is held at ``det_floor`` in magnitude
    (sign kept), so a near-singular ``A`` gives a large finite ``x``; without it
    a zero determinant gives ``inf``/``nan`` and the caller checks ``det``.

    >>> solve_2x2(np.array([[2.0, 0.0], [0.0, 4.0]]), np.array([2.0, 2.0]))[0].tolist()
    [1.0, 0.5]
    """
    a, bb, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    det = a * d - bb * c
    if det_floor is not None:
        det = np.where(det >= 0, 1.0, -1.0) * np.maximum(np.abs(det), det_floor)
    with np.errstate(divide="ignore", invalid="ignore"):
        x0 = (d * b[..., 0] - bb * b[..., 1]) / det
        x1 = (a * b[..., 1] - c * b[..., 0]) / det
    x = np.empty(x0.shape + (2,), np.result_type(x0, x1))         # not np.stack: its overhead, on small batches
    x[..., 0], x[..., 1] = x0, x1
    return x, det


def masked_quantile(values: np.ndarray, mask: np.ndarray, q: float, empty: float = np.inf) -> np.ndarray:
    """Lower ``q``-quantile along the last axis over the finite entries where ``mask``; ``empty`` where none.

    ``q = 0.5`` is the (lower) median.

    >>> masked_quantile(np.array([3.0, 1.0, 2.0, 9.0]), np.array([1, 1, 1, 0], bool), 0.5).item()
    2.0
    """
    keep = np.asarray(mask, bool) & np.isfinite(values)
    v = np.sort(np.where(keep, values, np.inf), axis=-1)
    count = keep.sum(-1)
    n = values.shape[-1]
    k = np.minimum(np.maximum(np.floor(q * (count - 1)).astype(np.int64), 0), max(n - 1, 0))
    flat = v.reshape(-1, n) if n else v.reshape(-1, 1)            # one gather by flat index (no take_along_axis)
    out = flat[np.arange(flat.shape[0]), k.reshape(-1)].reshape(k.shape) if n else np.full(k.shape, np.inf)
    return np.where(count > 0, out, empty)


def connected_components(adj: np.ndarray) -> np.ndarray:
    """Connected components of symmetric boolean adjacency ``(..., n, n)`` by min-label propagation.

    Returns labels ``(..., n)``: each node gets the smallest index in its
    component. Pointer jumping makes it converge in O(log n) sweeps on chains.

    >>> adj = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]], bool)
    >>> connected_components(adj).tolist()
    [0, 0, 2]
    """
    adj = np.asarray(adj, bool)
    n = adj.shape[-1]
    lead = adj.shape[:-2]
    adj = (adj | np.eye(n, dtype=bool)).reshape((-1, n, n))
    labels = np.broadcast_to(np.arange(n), (adj.shape[0], n)).copy()
    rows = (np.arange(adj.shape[0]) * n)[:, None]
    for _ in range(max(n, 1)):
        # the smallest neighbour label: a masked reduction, no (..., n, n) temporary of labels
        new = np.min(np.broadcast_to(labels[:, None, :], adj.shape), axis=-1, where=adj, initial=n)
        new = np.take(new, rows + new)                            # pointer jumping
        if np.array_equal(new, labels):
            break
        labels = new
    return labels.reshape(lead + (n,))


def normal_quantile(p: float) -> float:
    """Inverse standard normal CDF by bisection on :func:`math.erf` (no scipy).

    >>> round(normal_quantile(0.975), 6)
    1.959964
    """
    lo, hi = -10.0, 10.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if 0.5 * (1.0 + math.erf(mid / math.sqrt(2.0))) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


_normal_quantile_cached = functools.lru_cache(maxsize=64)(normal_quantile)   # the consensus asks for two p


def chi2_quantiles(p: float, dof) -> np.ndarray:
    """Wilson-Hilferty approximation of the chi-square ``p``-quantile over an array of ``dof`` (>= 1).

    Its relative error at p = 0.999 is 2.3 % for dof = 2, 1.4 % for dof = 4
    and 1.0 % for dof = 6, falling with dof (``tests/test_numerics.py`` checks
    it against the closed form for even dof). The consensus uses dof = 2 x its
    valid frames (10 with the default window), where a percent in a threshold
    is immaterial.

    >>> round(float(chi2_quantiles(0.5, 10)), 3)     # exact: 9.342
    9.348
    """
    d = np.maximum(np.asarray(dof, dtype=np.float64), 1.0)
    a = 2.0 / (9.0 * d)
    return d * np.maximum(1.0 - a + _normal_quantile_cached(float(p)) * np.sqrt(a), 0.0) ** 3


def norm2(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over a last axis of length 2: ``np.linalg.norm(v, axis=-1)``'s values, bit for bit.

    Written out (``sqrt(x*x + y*y)``, the sum NumPy's reduction forms for two terms), without
    ``linalg.norm``'s per-call overhead; it matters on the per-step paths.

    >>> float(norm2(np.array([3.0, 4.0])))
    5.0
    """
    x, y = v[..., 0], v[..., 1]
    return np.sqrt(x * x + y * y)
