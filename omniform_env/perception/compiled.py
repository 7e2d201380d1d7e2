"""The perception pipeline as one compiled pass over cameras (numba): the default backend's pipeline.

:func:`pipeline_update` does for each camera, in a loop, what
:class:`~omniform_env.perception.tracker.VisionPipeline`'s NumPy code does for a
chunk of cameras at once: the frames' geometry, the moments of eq. (14), the
static-ground consensus (warm start, random pairs, least quantile of squares, MSAC,
refits), the prediction by eq. (12), the followed robot's proximity group, its
rigid-motion check and the estimates (eq. 14 on the static points, eq. 15). Same
algorithm, same random pairs, same thresholds; only the order in which sums add
differs (a loop here, BLAS and pairwise sums in NumPy), so the estimates agree
with the NumPy pipeline's to rounding (about 1e-12) except where a point sits on an
inlier threshold to that precision and the two take different sides. One more
difference: when more unexplained points than ``candidates`` are eligible, points at
exactly the same distance from the anchor (quantised pixels make ties) are kept here
by index and there by ``np.argpartition``'s order; with the default 48 candidates
every eligible point is nearly always a candidate and the order does not matter.
``tests/test_compiled_pipeline.py`` measures the agreement. It runs wherever the
backend is compiled (:mod:`omniform_env.backend`); ``sensor.compiled_pipeline: 0`` or
``OMNIFORM_ENV_BACKEND=numpy`` runs the NumPy reference instead, which is not bit for
bit this.

Why it exists: at one world a pipeline update is about 1,400 small NumPy calls
(call overhead, about 0.6 ms per camera); here a camera costs tens of microseconds.

How it is fast without changing a bit: the loops run over the points along contiguous
rows (the moments frame by frame, the distances, the 3rd-nearest network over all
candidates at once) so that they vectorise, the selections and the masked gathers use
conditional cursors rather than data-dependent branches, a selection first brackets
its rank from a few sorted samples, and working arrays are allocated once per call, the
row-major ones with rows padded past K (rows 2 KiB apart all map to one L1 set). The
moments are kept moment-major only: a residual adds a frame's six terms in one pass, the
weighted sums of eq. (14) run as five chains a frame in registers (the zeroth moment's sum
is never needed), and the residual floor's serial sum is taken only where a cheap upper
bound of it cannot decide ``max(scale, floor)``. Every
floating-point operation that reaches a result is the one of the plain per-point loop,
in the same order: the results are those of that loop bit for bit (sums are never
reassociated, and no ``fastmath``).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from ..extras import require
from ..vision.kernels import mix_word
from .tracker import PipelineConstants, PipelineOutputs, PipelineSettings, PipelineState

numba = require("numba", "fast")

__all__ = ["pipeline_update", "update_cameras", "keyed_draws"]

_S32 = np.uint64(32)
_LOW32 = np.uint64(0xFFFFFFFF)


@numba.njit(cache=True)
def keyed_draws(keys, count, out):  # pragma: no cover - compiled; tested against VisionPipeline._draws
    """``uniform_pair(hash_keys(keys, count, t))`` for t < T into ``out (B, T, 2)``: the same integers, so the
    same draws; then ``count (B,)`` uint64 advanced by one in place (the next update's draws)."""
    B, T, _ = out.shape
    for b in range(B):
        h = mix_word(mix_word(np.uint64(0) ^ keys[b]) ^ count[b])
        for t in range(T):
            w = mix_word(h ^ np.uint64(t))
            out[b, t, 0] = np.float64(w >> _S32) * 2.0 ** -32
            out[b, t, 1] = np.float64(w & _LOW32) * 2.0 ** -32
        count[b] = count[b] + np.uint64(1)


@numba.njit(cache=True)
def _select_block(buf, src, n, k, low, high):  # pragma: no cover - compiled
    """The ``k``-th smallest of ``buf[src:src + n]`` (0-based; no NaN): a quickselect without data-dependent branches.

    Each round copies the values below a pivot and those above it to two other blocks
    (``buf[low:low + n]``, ``buf[high:high + n]``; conditional cursors: the hot loop has no
    unpredictable branch) and keeps the block holding rank ``k``.
    """
    while n > 1:
        a, b, c = buf[src], buf[src + n // 2], buf[src + n - 1]
        pivot = max(min(a, b), min(max(a, b), c))     # median of three
        lt, gt = 0, 0
        for i in range(n):
            v = buf[src + i]
            buf[low + lt] = v
            lt += v < pivot
            buf[high + gt] = v
            gt += v > pivot
        if k < lt:
            n = lt
            src, low = low, src
        elif k < n - gt:
            return pivot
        else:
            k -= n - gt
            n = gt
            src, high = high, src
    return buf[src]


_SAMPLES = 15
"""Values sampled to bracket the wanted rank before the selection proper (:func:`_select_value`)."""


@numba.njit(cache=True)
def _select_value(buf, n, k):  # pragma: no cover - compiled
    """The ``k``-th smallest of ``buf[:n]`` (0-based; no NaN): an exact selection; ``buf`` holds ``4 n`` values.

    ``_SAMPLES`` values at evenly spaced places, sorted, give two values bracketing rank ``k``
    with high odds; one pass counts the values below the bracket and gathers those in it
    (conditional cursors), and a :func:`_select_block` over the few gathered finds the value.
    Where rank ``k`` falls outside the bracket, the quickselect runs over all ``n`` instead.
    A value is a value, so any exact selection returns the same one. ``buf[:n]`` is the
    input, the rest scratch (all overwritten).
    """
    if n <= 4 * _SAMPLES:
        return _select_block(buf, 0, n, k, n, 2 * n)
    smp = 3 * n                                        # the sorted sample, by insertion
    for s in range(_SAMPLES):
        v = buf[((s + 1) * n) // (_SAMPLES + 1)]
        p = s
        while p > 0 and buf[smp + p - 1] > v:
            buf[smp + p] = buf[smp + p - 1]
            p -= 1
        buf[smp + p] = v
    r = ((_SAMPLES + 1) * (k + 1)) // n - 1           # the sample nearest rank k, and two either side
    lo = buf[smp + r - 2] if r - 2 >= 0 else -np.inf
    hi = buf[smp + r + 2] if r + 2 < _SAMPLES else np.inf
    below, cnt = 0, 0
    for i in range(n):
        v = buf[i]
        below += v < lo
        buf[n + cnt] = v
        cnt += (v >= lo) & (v <= hi)
    if below <= k < below + cnt:
        return _select_block(buf, n, cnt, k - below, n + cnt, n + 2 * cnt)
    return _select_block(buf, 0, n, k, n, 2 * n)


@numba.njit(cache=True, inline="always")
def _quantile_rank(q, count):  # pragma: no cover - compiled
    """0-based rank of the lower ``q``-quantile among ``count >= 1`` values (``numerics.masked_quantile``'s k)."""
    return max(int(np.floor(q * (count - 1))), 0)


@numba.njit(cache=True)
def _masked_quantile(values, mask, q, empty, buf):  # pragma: no cover - compiled
    """:func:`~omniform_env.numerics.masked_quantile` of one row: the lower ``q``-quantile of the finite masked
    values."""
    count = 0
    for i in range(values.shape[0]):                   # compacted with a conditional cursor, not a branch
        v = values[i]
        buf[count] = v
        count += mask[i] and np.isfinite(v)
    if count == 0:
        return empty
    return _select_value(buf, count, _quantile_rank(q, count))


@numba.njit(cache=True)
def _solve_sums(s0, s1, s2, s3, s4, s5, ridge):  # pragma: no cover - compiled
    """``estimators._solve_moment_sums`` of one set of summed moments: ``(u0, u1, ok)``."""
    a, b, d = s3 + ridge, s4, s5 + ridge
    det = a * d - b * b
    if det != 0.0:
        u0, u1 = (d * s1 - b * s2) / det, (a * s2 - b * s1) / det
    else:                                                         # NumPy's x / 0: inf or nan
        num0, num1 = d * s1 - b * s2, a * s2 - b * s1
        u0 = np.nan if num0 == 0.0 or num0 != num0 else np.inf * np.sign(num0)
        u1 = np.nan if num1 == 0.0 or num1 != num1 else np.inf * np.sign(num1)
    scale = (s3 + s5 + 2 * ridge) ** 2
    return u0, u1, abs(det) > 1e-14 * max(scale, 1e-300)


@numba.njit(cache=True)
def _accumulate_frame(Mt, n, coef, j, out):  # pragma: no cover - compiled
    """Frame ``j``'s terms of the residual ``|f - H u|^2``: ``out[:n] += coef[c] Mt[c]`` for its six ``c``, in order.

    Zero coefficients skipped; ``Mt (m 6, n)`` the moments moment-major. A frame whose six
    coefficients are all nonzero (the usual case) adds its six terms in one pass (left to right:
    the same operations in the same order, ``out`` loaded and stored once).
    """
    k = 6 * j
    a0, a1, a2, a3, a4, a5 = coef[k], coef[k + 1], coef[k + 2], coef[k + 3], coef[k + 4], coef[k + 5]
    if a0 != 0.0 and a1 != 0.0 and a2 != 0.0 and a3 != 0.0 and a4 != 0.0 and a5 != 0.0:
        r0, r1, r2, r3, r4, r5 = Mt[k], Mt[k + 1], Mt[k + 2], Mt[k + 3], Mt[k + 4], Mt[k + 5]
        for i in range(n):
            out[i] = out[i] + a0 * r0[i] + a1 * r1[i] + a2 * r2[i] + a3 * r3[i] + a4 * r4[i] + a5 * r5[i]
        return
    for c in range(k, k + 6):
        a = coef[c]
        if a != 0.0:
            r = Mt[c]
            for i in range(n):
                out[i] += a * r[i]


@numba.njit(cache=True)
def _accumulate(Mt, n, coef, j0, out):  # pragma: no cover - compiled
    """The residual ``|f - H u|^2`` over frames ``j0 ..`` before its clip at 0: :func:`_accumulate_frame` of each."""
    for j in range(j0, Mt.shape[0] // 6):
        _accumulate_frame(Mt, n, coef, j, out)


@numba.njit(cache=True)
def _residuals(Mt, n, m, T, coef, E):  # pragma: no cover - compiled
    """``E[t, :n]``: the residuals of the coefficients ``coef[t]`` for t < T before their clip (:func:`_accumulate`).

    Frame by frame, every hypothesis' terms of a frame before the next frame's: its six rows of
    moments stay in cache across the hypotheses (each residual still adds its terms in frame order).
    """
    for t in range(T):
        for i in range(n):
            E[t, i] = 0.0
    for j in range(m):
        for t in range(T):
            _accumulate_frame(Mt, n, coef[t], j, E[t])


@numba.njit(cache=True)
def _clip_quantile(raw, out, n, mask, q, buf):  # pragma: no cover - compiled
    """``out = raw`` clipped at 0 (the residual's clip) and its :func:`_masked_quantile` over ``mask``, in one pass."""
    count = 0
    for i in range(n):
        v = raw[i]
        if v < 0.0:
            v = 0.0
        out[i] = v
        buf[count] = v
        count += mask[i] and np.isfinite(v)
    if count == 0:
        return np.inf
    return _select_value(buf, count, _quantile_rank(q, count))


@numba.njit(cache=True)
def _coefficients(u, frames, coef):  # pragma: no cover - compiled
    """The residual's coefficients ``(m 6,)`` of the moments for per-frame motion ``u (m, 2)`` (frames masked)."""
    m = u.shape[0]
    for j in range(m):
        u0, u1 = u[j, 0], u[j, 1]
        k = 6 * j
        if frames[j]:
            coef[k] = 1.0
            coef[k + 1], coef[k + 2] = -2.0 * u0, -2.0 * u1
            coef[k + 3], coef[k + 4], coef[k + 5] = u0 * u0, 2.0 * u0 * u1, u1 * u1
        else:
            for c in range(6):
                coef[k + c] = 0.0


@numba.njit(cache=True)
def _weighted_solve(Mt, n, m, w, ridge, u, ok, idx, frames):  # pragma: no cover - compiled
    """Eq. (14) per frame on the points of ``w`` (bool, n) from moment-major ``Mt (6 m, n)``: ``u (m, 2)``, ``ok (m,)``.

    Only the frames of ``frames (m,)`` (the others' ``u``, ``ok`` left as they are). Each sum adds
    its points in index order (:func:`_frame_sums`). ``idx (>= n,)`` int: scratch.
    """
    count = 0
    for i in range(n):                                 # the points first, with a conditional cursor (no branch)
        idx[count] = i
        count += w[i]
    for j in range(m):
        if frames[j]:
            s1, s2, s3, s4, s5 = _frame_sums(Mt, 6 * j, idx, count)
            u[j, 0], u[j, 1], ok[j] = _solve_sums(0.0, s1, s2, s3, s4, s5, ridge)


@numba.njit(cache=True)
def _frame_sums(Mt, k, idx, count):  # pragma: no cover - compiled
    """The sums of moments ``k + 1 .. k + 5`` (one frame's, but its zeroth) over points ``idx[:count]``, in that order.

    Five chains in registers (the sums of eq. 14's solve; it never reads the zeroth moment's).
    """
    r1, r2, r3, r4, r5 = Mt[k + 1], Mt[k + 2], Mt[k + 3], Mt[k + 4], Mt[k + 5]
    s1 = s2 = s3 = s4 = s5 = 0.0
    for q in range(count):
        i = idx[q]
        s1 += r1[i]
        s2 += r2[i]
        s3 += r3[i]
        s4 += r4[i]
        s5 += r5[i]
    return s1, s2, s3, s4, s5


@numba.njit(cache=True)
def _valid_first(ok, n, order):  # pragma: no cover - compiled
    """``order[:n]``: the valid points first, then the others, each in index order (the pairs' draw order)."""
    k = 0
    for i in range(n):
        if ok[i]:
            order[k] = i
            k += 1
    for i in range(n):
        if not ok[i]:
            order[k] = i
            k += 1


@numba.njit(cache=True)
def _warm_start(m, warm, cw):  # pragma: no cover - compiled
    """Hypothesis 0 from last step's fit, its unknown (NaN) frames 0 for now (:func:`_warm_fill`).

    Writes ``cw.hyp[0]`` and the known frames (``cw.work_b[2, :m]``, the unknown ones in
    ``cw.work_b[2, 3 m:4 m]``); returns whether a frame is unknown.
    """
    hyp, known, unknown = cw.hyp, cw.work_b[2, :m], cw.work_b[2, 3 * m:4 * m]
    all_known = True
    for j in range(m):
        known[j] = np.isfinite(warm[j, 0]) and np.isfinite(warm[j, 1])
        unknown[j] = not known[j]
        all_known = all_known and known[j]
    for j in range(m):
        hyp[0, j, 0] = warm[j, 0] if known[j] else 0.0
        hyp[0, j, 1] = warm[j, 1] if known[j] else 0.0
    return not all_known


@numba.njit(cache=True)
def _warm_fill(Mt, ok, n, m, quantile, refit_ridge, cw):  # pragma: no cover - compiled
    """Hypothesis 0's unknown frames by eq. (14) on the best quantile of points under its known frames.

    ``cw.scratch[2]`` holds the residuals of the known frames (:func:`_residuals` of
    :func:`_warm_start`'s coefficients); on return, those of the whole hypothesis (the known
    frames' terms kept where no known frame follows an unknown one, else summed again in order).
    """
    hyp, coef, buf, allf = cw.hyp, cw.coef[0], cw.sel_buf, cw.work_b[2, m:2 * m]
    e, E0 = cw.scratch[0], cw.scratch[2]
    fill, best = cw.work_m[0], cw.work_b[0]
    known, fok, unknown = cw.work_b[2, :m], cw.work_b[2, 2 * m:3 * m], cw.work_b[2, 3 * m:4 * m]
    qv = _clip_quantile(E0, e, n, ok, quantile, buf)
    first_unknown = 0                                  # the frames before it hold the same coefficients in E[0]
    while known[first_unknown]:
        first_unknown += 1
    reuse = True
    for j in range(first_unknown, m):
        reuse = reuse and not known[j]
    for i in range(n):
        best[i] = ok[i] and e[i] <= qv
    _weighted_solve(Mt, n, m, best, refit_ridge, fill, fok, cw.widx, unknown)     # the other frames are not read
    for j in range(m):
        if not known[j]:
            hyp[0, j, 0] = fill[j, 0] if fok[j] else 0.0
            hyp[0, j, 1] = fill[j, 1] if fok[j] else 0.0
    allf[:] = True
    _coefficients(hyp[0], allf, coef)
    if not reuse:
        for i in range(n):
            E0[i] = 0.0
        first_unknown = 0
    _accumulate(Mt, n, coef, first_unknown, E0)


@numba.njit(cache=True)
def _pair_hypotheses(Mt, order, n, m, count, draws, first, pair_ridge, hyp):  # pragma: no cover - compiled
    """``hyp[first:]``: eq. (14) on random pairs of distinct valid points (``estimators._pair_hypotheses``)."""
    c = max(count, 2)
    for t in range(draws.shape[0]):
        k1 = int(np.floor(draws[t, 0] * c))
        k2 = (k1 + 1 + int(np.floor(draws[t, 1] * (c - 1)))) % c
        a, b = order[min(k1, n - 1)], order[min(k2, n - 1)]
        for j in range(m):
            k = 6 * j
            u0, u1, _ = _solve_sums(0.0, Mt[k + 1, a] + Mt[k + 1, b], Mt[k + 2, a] + Mt[k + 2, b],
                                    Mt[k + 3, a] + Mt[k + 3, b], Mt[k + 4, a] + Mt[k + 4, b],
                                    Mt[k + 5, a] + Mt[k + 5, b], pair_ridge)
            hyp[first + t, j, 0] = u0 if np.isfinite(u0) else 0.0
            hyp[first + t, j, 1] = u1 if np.isfinite(u1) else 0.0


@numba.njit(cache=True)
def _residual_floor(Mt, n, m, count, D, ridge_floor, tiny):  # pragma: no cover - compiled
    """``estimators._residual_floor``: the round-off floor of a residual on noise-free data."""
    fsq = 0.0
    for j in range(m):
        row = Mt[6 * j]
        for i in range(n):
            fsq += row[i]
    return ridge_floor * (fsq / max(count * max(D, 1), 1)) * D + tiny


_ROUNDING = 2.0 ** -53
"""The unit roundoff of float64."""


@numba.njit(cache=True)
def _residual_floor_bound(Mt, n, m, count, D, ridge_floor, tiny):  # pragma: no cover - compiled
    """An upper bound of :func:`_residual_floor` at a fraction of its cost (NaN where a moment is NaN).

    The zeroth moments (each >= 0 or NaN) summed in eight interleaved partial sums (an order that
    runs in parallel, not the floor's): any order's sum of N such terms is within ``(N - 1) u`` of
    the exact one (u the unit roundoff), so the floor's sum is at most this one times
    ``1 + 4 N u``; then the floor's own operations, which never decrease in the sum.
    """
    p0 = p1 = p2 = p3 = p4 = p5 = p6 = p7 = 0.0
    for j in range(m):
        row = Mt[6 * j]
        i = 0
        while i + 8 <= n:
            p0 += row[i]
            p1 += row[i + 1]
            p2 += row[i + 2]
            p3 += row[i + 3]
            p4 += row[i + 4]
            p5 += row[i + 5]
            p6 += row[i + 6]
            p7 += row[i + 7]
            i += 8
        while i < n:
            p0 += row[i]
            i += 1
    fsq = (((p0 + p1) + (p2 + p3)) + ((p4 + p5) + (p6 + p7))) * (1.0 + 4.0 * (m * n) * _ROUNDING)
    return ridge_floor * (fsq / max(count * max(D, 1), 1)) * D + tiny


@numba.njit(cache=True)
def _floor_max(x, fl, Mt, n, m, count, D, ridge_floor, tiny):  # pragma: no cover - compiled
    """``max(x, floor)`` of :func:`_residual_floor`, the floor summed only where it can decide.

    ``fl (3,)``: its bound (:func:`_residual_floor_bound`), the floor and whether that is summed yet.
    Where ``x`` exceeds the bound, it exceeds the floor and is the maximum.
    """
    if x > fl[0]:
        return x
    if fl[2] == 0.0:
        fl[1] = _residual_floor(Mt, n, m, count, D, ridge_floor, tiny)
        fl[2] = 1.0
    return max(x, fl[1])


@numba.njit(cache=True)
def _lqs_scale(ok, n, T, quantile, cw):  # pragma: no cover - compiled
    """The least ``quantile`` of squares of the residuals ``cw.scratch[2:2 + T]`` (clipped at 0 in place)."""
    E, buf = cw.scratch[2:2 + T], cw.sel_buf
    qmin = np.inf
    for t in range(T):
        Et = E[t]
        if qmin < np.inf:                              # a quantile below qmin needs k + 1 values below it
            valid = 0
            below = 0
            for i in range(n):                         # clipped and counted in one pass
                v = Et[i]
                v = 0.0 if v < 0.0 else v
                Et[i] = v
                valid += ok[i] and np.isfinite(v)
                below += ok[i] and v < qmin
            if valid == 0 or below < _quantile_rank(quantile, valid) + 1:
                continue                               # this hypothesis' quantile is not lower: skip the selection
            qv = _masked_quantile(Et[:n], ok, quantile, np.inf, buf)
        else:
            qv = _clip_quantile(Et, Et, n, ok, quantile, buf)
        qmin = min(qmin, qv)
    return qmin


@numba.njit(cache=True)
def _msac(ok, n, T, tau2, cw, inlier):  # pragma: no cover - compiled
    """``estimators._msac``: the hypothesis of least truncated score (returned); ``inlier``: its points below tau2."""
    E, scores = cw.scratch[2:2 + T], cw.scores
    for t0 in range(0, T, 4):                          # each score summed over the points in order, four at a
        r0, r1, r2, r3 = E[t0], E[min(t0 + 1, T - 1)], E[min(t0 + 2, T - 1)], E[min(t0 + 3, T - 1)]
        s0 = s1 = s2 = s3 = 0.0                        # time in registers (past T: row T - 1 again, not kept)
        for i in range(n):
            if ok[i]:
                s0 += min(r0[i], tau2)
                s1 += min(r1[i], tau2)
                s2 += min(r2[i], tau2)
                s3 += min(r3[i], tau2)
        scores[t0] = s0
        if t0 + 1 < T:
            scores[t0 + 1] = s1
        if t0 + 2 < T:
            scores[t0 + 2] = s2
        if t0 + 3 < T:
            scores[t0 + 3] = s3
    best_t, best_score = 0, np.inf
    for t in range(T):
        if scores[t] < best_score:
            best_t, best_score = t, scores[t]
    for i in range(n):
        inlier[i] = ok[i] and E[best_t, i] < tau2
    return best_t


@numba.njit(cache=True)
def _score_rows(ok, n, score_points):  # pragma: no cover - compiled
    """The rows up to the ``score_points``-th valid point (``tracker.SCORE_POINTS``; all ``n`` when 0 or fewer)."""
    seen = 0
    for i in range(n if score_points > 0 else 0):
        seen += ok[i]
        if seen == score_points:
            return i + 1
    return n


@numba.njit(cache=True)
def _inliers(Mt, ok, n, coef, tau2, e, inlier):  # pragma: no cover - compiled
    """``inlier[:n]``: the valid points whose residual under ``coef`` (every frame, :func:`_accumulate`) is below
    ``tau2``; ``e[:n]`` those residuals, clipped at 0 (the same values as the scored rows')."""
    for i in range(n):
        e[i] = 0.0
    _accumulate(Mt, n, coef, 0, e)
    for i in range(n):
        v = e[i]
        v = 0.0 if v < 0.0 else v
        e[i] = v
        inlier[i] = ok[i] and v < tau2


@numba.njit(cache=True)
def _refit(Mt, ok, n, m, count, D, tau2, chi_inlier, chi_median, consts, cw, inlier, u_ref):  # pragma: no cover
    """``estimators._refit``: least-squares refits on the inliers until they stay; ``u_ref`` refined; returns tau^2."""
    e, u_new, new = cw.scratch[0], cw.work_m[2], cw.work_b[1]
    allf, fok = cw.work_b[2, m:2 * m], cw.work_b[2, 2 * m:3 * m]
    allf[:] = True
    for _ in range(consts.n_refits):
        _weighted_solve(Mt, n, m, inlier, consts.refit_ridge, u_new, fok, cw.widx, allf)
        size = 0
        for i in range(n):
            if inlier[i]:
                size += 1
        if size >= 2:
            u_ref[:] = u_new
        _coefficients(u_ref, allf, cw.coef[0])
        for i in range(n):
            e[i] = 0.0
        _accumulate(Mt, n, cw.coef[0], 0, e)
        qv = _clip_quantile(e, e, n, inlier, 0.5, cw.sel_buf)
        if size > 2:
            tau2 = _floor_max(qv / chi_median * chi_inlier, cw.floor, Mt, n, m, count, D, consts.ridge_floor,
                              consts.tiny)
        kept = 0
        for i in range(n):
            new[i] = ok[i] and e[i] < tau2
            if new[i]:
                kept += 1
        if kept < 2:
            new[:n] = inlier[:n]
        same = True
        for i in range(n):
            if new[i] != inlier[i]:
                same = False
                break
        if same:
            break
        inlier[:n] = new[:n]
    return tau2


@numba.njit(cache=True)
def _consensus(Mt, ok, n, m, count, D, draws, warm, use_warm, chi_inlier, chi_quantile, chi_median, consts, cw,
               inlier, u_out):  # pragma: no cover - compiled
    """``estimators.consensus_from_moments`` of one camera; writes ``inlier (n,)``, ``u_out (m, 2)``, returns tau^2.

    ``count``: the valid points ``ok[:n].sum()``; ``chi_*``: the quantiles at this camera's dof;
    ``cw``: :class:`ConsensusWork` (reused across cameras).
    """
    T = draws.shape[0] + (1 if use_warm else 0)
    _valid_first(ok, n, cw.order)
    _pair_hypotheses(Mt, cw.order, n, m, count, draws, 1 if use_warm else 0, consts.pair_ridge, cw.hyp)
    partial = use_warm and _warm_start(m, warm, cw)
    allf = cw.work_b[2, m:2 * m]
    allf[:] = True
    for t in range(T):                                 # the warm start's known frames only, the pairs' all frames
        _coefficients(cw.hyp[t], cw.work_b[2, :m] if use_warm and t == 0 else allf, cw.coef[t])
    ns = _score_rows(ok, n, consts.score_points)       # the hypotheses made and scored on the points of rows < ns
    _residuals(Mt, ns, m, T, cw.coef, cw.scratch[2:2 + T])
    if partial:
        _warm_fill(Mt, ok, ns, m, consts.quantile, consts.refit_ridge, cw)
    fl = cw.floor                                      # the residual floor: its bound now, itself where needed
    fl[0], fl[2] = _residual_floor_bound(Mt, n, m, count, D, consts.ridge_floor, consts.tiny), 0.0
    # least quantile of squares sets the scale; MSAC picks the hypothesis
    qmin = _lqs_scale(ok, ns, T, consts.quantile, cw)
    tau2 = _floor_max(qmin / chi_quantile * chi_inlier, fl, Mt, n, m, count, D, consts.ridge_floor, consts.tiny)
    u_ref = cw.work_m[1]
    best = _msac(ok, ns, T, tau2, cw, inlier)
    if ns < n:                                         # its inliers among all the points
        _inliers(Mt, ok, n, cw.coef[best], tau2, cw.scratch[0], inlier)
    u_ref[:] = cw.hyp[best]
    tau2 = _refit(Mt, ok, n, m, count, D, tau2, chi_inlier, chi_median, consts, cw, inlier, u_ref)
    if count < 2 or D == 0:                            # degenerate: every valid point static, no motion
        inlier[:n] = ok[:n]
        u_ref[:] = 0.0
    u_out[:] = u_ref
    return tau2


@numba.njit(cache=True)
def _interaction(x, y, zg):  # pragma: no cover - compiled
    """``geometry.camera._interaction_coefficients``: the entries a, b, c of eq. (12)'s H and G."""
    z = 0.5 * (x * x + y * y - 1.0)
    s = z / (zg * (1.0 + z))
    return s * (1.0 + z - x * x), -s * x * y, s * (1.0 + z - y * y)


@numba.njit(cache=True)
def _solve3(A, rhs, x):  # pragma: no cover - compiled
    """``A x = rhs`` for a 3 x 3 ``A`` by Gaussian elimination with partial pivoting into ``x (3,)`` (A, rhs
    overwritten)."""
    for col in range(3):
        piv = col
        for r in range(col + 1, 3):
            if abs(A[r, col]) > abs(A[piv, col]):
                piv = r
        if piv != col:
            for q in range(3):
                A[col, q], A[piv, q] = A[piv, q], A[col, q]
            rhs[col], rhs[piv] = rhs[piv], rhs[col]
        for r in range(col + 1, 3):
            f = A[r, col] / A[col, col]
            for q in range(col, 3):
                A[r, q] -= f * A[col, q]
            rhs[r] -= f * rhs[col]
    for r in range(2, -1, -1):
        acc = rhs[r]
        for q in range(r + 1, 3):
            acc -= A[r, q] * x[q]
        x[r] = acc / A[r, r]


@numba.njit(cache=True, error_model="numpy")          # IEEE division, no zero check: 1 + z >= 1/2 here
def _frame_moments(x, y, f0s, f1s, keep, fj, m0, m1, m2, m3, m4, m5, halfz, one, inv_z):  # pragma: no cover
    """``estimators._moments`` of one frame over the points: six rows ``(K,)`` from ``x, y, f0s, f1s (K,)``.

    H in the points' precision, the moments in float64 from its rounded entries;
    ``keep (K,)`` 1.0 or 0.0 times ``fj`` (the frame's 1.0 or 0.0) masks them. One
    contiguous row per quantity, so that the loop vectorises (the same operations per point).
    """
    for i in range(x.shape[0]):
        xx, yy = x[i], y[i]
        z = halfz * (xx * xx + yy * yy - one)
        qz = z * inv_z
        sz = qz / (one + z)
        a, c = np.float64(sz * xx * xx - qz), np.float64(sz * xx * yy)
        f0, f1 = np.float64(f0s[i]), np.float64(f1s[i])
        yv, xv = np.float64(yy), np.float64(xx)
        k = keep[i] * fj
        m0[i] = (f0 * f0 + f1 * f1) * k
        m1[i] = (a * f0 + c * f1) * k
        m2[i] = (yv * f0 - xv * f1) * k
        m3[i] = (a * a + c * c) * k
        m4[i] = (a * yv - c * xv) * k
        m5[i] = (yv * yv + xv * xv) * k


@numba.njit(cache=True)
def _moments(pts, cam, fmask, half, one, halfz, inv_z, ok, keep, px, py, bx, by, fx, fy, midx, midy,
             Mt):  # pragma: no cover - compiled
    """The frames' geometry (``tracker.track_geometry``) and the moments (``estimators._moments``) of camera ``cam``.

    Frame-major, so that each loop runs over the points: ``fx, fy, midx, midy (m, K)``
    the flows and the mid-interval pixels in the points' precision, ``Mt (6 m, K)`` the
    moments moment-major; ``ok, keep, px, py (K,)``; ``bx, by (K,)`` scratch.
    """
    K, Dp = pts.shape[1], pts.shape[2]
    m = midx.shape[0]
    for i in range(K):
        ok[i] = pts[cam, i, Dp - 1] > 0.5
        keep[i] = 1.0 if ok[i] else 0.0
        px[i], py[i] = pts[cam, i, 0], pts[cam, i, 1]
        bx[i], by[i] = pts[cam, i, 0], pts[cam, i, 1]
    for j in range(m - 1, -1, -1):                     # back along the track, half a step to each mid-point
        for i in range(K):
            f0, f1 = pts[cam, i, 2 + 2 * j], pts[cam, i, 3 + 2 * j]
            fx[j, i], fy[j, i] = f0, f1
            hx, hy = half * f0, half * f1
            midx[j, i], midy[j, i] = bx[i] - hx, by[i] - hy
            bx[i] -= hx + hx
            by[i] -= hy + hy
    for j in range(m):
        o = 6 * j
        _frame_moments(midx[j], midy[j], fx[j], fy[j], keep, 1.0 if fmask[j] else 0.0, Mt[o], Mt[o + 1], Mt[o + 2],
                       Mt[o + 3], Mt[o + 4], Mt[o + 5], halfz, one, inv_z)


@numba.njit(cache=True)
def _distances(px, py, x0, y0, out):  # pragma: no cover - compiled
    """``out[i] = |p_i - (x0, y0)|`` in the points' precision, every point (vectorised; callers read the ones
    they need)."""
    for i in range(px.shape[0]):
        dx, dy = px[i] - x0, py[i] - y0
        out[i] = np.sqrt(dx * dx + dy * dy)


@numba.njit(cache=True)
def _pair_distances(cx, cy, n, dcc):  # pragma: no cover - compiled
    """``dcc[r, s] = |p_r - p_s|`` in the points' precision for ``r, s < n``: symmetric bit for bit ((-d)^2 is d^2)."""
    for r in range(n):
        xr, yr = cx[r], cy[r]
        row = dcc[r]
        for s in range(n):
            dx, dy = xr - cx[s], yr - cy[s]
            row[s] = np.sqrt(dx * dx + dy * dy)


@numba.njit(cache=True)
def _third_nearest(dcc, n, low, out):  # pragma: no cover - compiled
    """Each row's 3rd smallest distance to the others (inf when fewer): ``out[:n]``; False (nothing written) on a NaN.

    A min/max network over the sorted three, updated for all rows at once per column
    (``dcc`` is symmetric), so the loop vectorises and has no branch. ``low (3, >= n)`` scratch.
    """
    l0, l1, l2 = low[0], low[1], low[2]
    for r in range(n):
        l0[r] = np.inf
        l1[r] = np.inf
        l2[r] = np.inf
    nan = False
    for s in range(n):
        col = dcc[s]                                   # dcc[s, r] is dcc[r, s]
        for r in range(n):
            v = np.float64(col[r])
            nan = nan | np.isnan(v)
            v = np.inf if r == s else v
            a0, a1, a2 = l0[r], l1[r], l2[r]
            b2 = a2 if a2 < v else v
            b1 = a1 if a1 < v else v
            l2[r] = a1 if a1 > b2 else b2
            l1[r] = a0 if a0 > b1 else b1
            l0[r] = a0 if a0 < v else v
    if nan:
        return False
    for r in range(n):
        out[r] = l2[r]
    return True


@numba.njit(cache=True, inline="always")
def _float_lt(a, b):  # pragma: no cover - compiled
    """NumPy's sort order of floats: NaN after everything."""
    return a < b or (np.isnan(b) and not np.isnan(a))


@numba.njit(cache=True, inline="always")
def _add_row(normal, g0, g1, g2, f):  # pragma: no cover - compiled
    """``normal`` = (G^T f, upper G^T G) plus one row ``(g0, g1, g2)`` of G and its flow ``f`` (the rigid check)."""
    h0, h1, h2, s00, s01, s02, s11, s12, s22 = normal
    return (h0 + g0 * f, h1 + g1 * f, h2 + g2 * f, s00 + g0 * g0, s01 + g0 * g1, s02 + g0 * g2,
            s11 + g1 * g1, s12 + g1 * g2, s22 + g2 * g2)


ConsensusWork = namedtuple("ConsensusWork", ["scratch", "sel_buf", "hyp", "work_m", "work_b", "order", "coef",
                                             "scores", "widx", "floor"])
"""The consensus's working arrays (:func:`_consensus`), allocated once per call and reused by every camera."""
CameraWork = namedtuple("CameraWork", ["Mt", "px", "py", "bx", "by", "keep", "flx", "fly", "midx", "midy", "ok",
                                       "fmask", "inlier", "inlier_w", "u", "warm"])
"""One camera's points, moments (``Mt`` moment-major), masks and fit (:func:`_moments`)."""
GroupWork = namedtuple("GroupWork", ["cand", "cand_d", "elig", "dist_p", "group", "dcc", "kth", "l012", "cx", "cy",
                                     "row_buf", "all_c", "low", "seen", "stack"])
"""The followed robot's candidates and group (:func:`_local_group`, :func:`_link_group`)."""
RigidWork = namedtuple("RigidWork", ["theta", "A", "rhs", "inter"])
"""The rigid-motion fit per frame (:func:`_rigid_check`)."""


@numba.njit(cache=True)
def _work_arrays(K, m, T_all, C, kk, pts):  # pragma: no cover - compiled
    """The working arrays of one call (``pts``' dtype for the points); row-major ones padded past K.

    Rows 64 bytes apart mod 4 KiB: a walk down a column of them meets no L1 set conflicts
    (2 KiB apart, K = 256, it thrashes one set).
    """
    Kp, C1, dt = K + 8, max(C, 1), pts.dtype
    cw = ConsensusWork(np.empty((2 + T_all + 2, Kp)), np.empty(4 * K), np.empty((T_all + 1, m, 2)),
                       np.empty((3, m, 2)), np.empty((3, max(K, 4 * m)), np.bool_), np.empty(K, np.int64),
                       np.empty((T_all + 1, 6 * m)), np.empty(T_all + 1), np.empty(K, np.int64), np.empty(3))
    cam = CameraWork(np.empty((6 * m, Kp)), np.empty(K, dt), np.empty(K, dt), np.empty(K, dt), np.empty(K, dt),
                     np.empty(K), np.empty((m, K), dt), np.empty((m, K), dt), np.empty((m, K), dt),
                     np.empty((m, K), dt), np.empty(K, np.bool_), np.empty(m, np.bool_), np.empty(K, np.bool_),
                     np.empty(K, np.bool_), np.empty((m, 2)), np.empty((m, 2)))
    gw = GroupWork(np.empty(C1, np.int64), np.empty(C1), np.empty(K, np.int64), np.empty(K, dt),
                   np.empty(C1, np.bool_), np.empty((C1, C1), dt), np.empty(C1), np.empty((3, C1)), np.empty(C1, dt),
                   np.empty(C1, dt), np.empty(4 * C1), np.ones(C1, np.bool_), np.empty(kk + 1),
                   np.empty(C1, np.bool_), np.empty(C1, np.int64))
    rw = RigidWork(np.zeros((m, 3)), np.empty((3, 3)), np.empty(3), np.empty((C1, m, 3)))
    return cam, cw, gw, rw


@numba.njit(cache=True)
def _count(mask):  # pragma: no cover - compiled
    n = 0
    for i in range(mask.shape[0]):
        if mask[i]:
            n += 1
    return n


@numba.njit(cache=True)
def _camera_consensus(cam, fr, D, cue, draws, state, settings, consts, cw_, cw, counts):  # pragma: no cover
    """The static-ground consensus of camera ``cam``, warm-started where last step's fit continues.

    ``tracker._consensus``: writes ``cw_.inlier`` and ``cw_.u``, the camera's consensus state and
    ``counts`` (warm, cold, refit_cold); returns tau^2.
    """
    m, K = state.u_last.shape[1], cw_.ok.shape[0]
    ok, inlier, u, warm = cw_.ok, cw_.inlier, cw_.u, cw_.warm
    n_ok = _count(ok)
    wh = settings.warm_hypotheses
    last = state.frames_last[cam]
    use_warm = wh > 0 and last >= 1 and fr == min(last + 1, m) and not cue
    cold = (not use_warm) and fr > 0
    tau2 = 0.0
    inlier[:] = ok
    u[:] = 0.0
    chi_in, chi_q, chi_med = settings.chi_inlier[D], settings.chi_quantile[D], settings.chi_median[D]
    if use_warm:
        for j in range(m - 1):
            warm[j] = state.u_last[cam, j + 1]
        warm[m - 1] = np.nan
        tau2 = _consensus(cw_.Mt, ok, K, m, n_ok, D, draws[:wh], warm, True, chi_in, chi_q, chi_med, consts,
                          cw, inlier, u)
        share = _count(inlier) / max(n_ok, 1)
        var = tau2 / chi_in
        if share >= consts.warm_keep * state.inlier_share[cam] and var <= consts.scale_growth * state.noise_var[cam]:
            counts[0] += 1
        else:
            counts[2] += 1
            cold = True
    if cold:
        tau2 = _consensus(cw_.Mt, ok, K, m, n_ok, D, draws[wh:], warm, False, chi_in, chi_q, chi_med, consts,
                          cw, inlier, u)
        if not use_warm:
            counts[1] += 1
    state.u_last[cam] = u
    state.frames_last[cam] = fr
    state.inlier_share[cam] = _count(inlier) / max(n_ok, 1)
    state.noise_var[cam] = tau2 / chi_in
    return tau2


@numba.njit(cache=True)
def _predict(cam, hold, state, u, zg, dt, bound):  # pragma: no cover - compiled
    """``tracker._predict``: the followed robot's pixel moved over one step by eq. (12) (held at a cue or reset).

    Clipped to +-``bound`` (``tracker.PREDICTION_BOUND``; NaN stays NaN, as ``np.clip`` keeps it).
    """
    m = u.shape[0]
    lx, ly = state.pred[cam, 0], state.pred[cam, 1]
    if hold:
        return lx, ly
    a, b, c = _interaction(lx, ly, zg)
    un0, un1 = u[m - 1, 0], u[m - 1, 1]
    un0 = 0.0 if un0 != un0 else min(max(un0, -1.7976931348623157e308), 1.7976931348623157e308)
    un1 = 0.0 if un1 != un1 else min(max(un1, -1.7976931348623157e308), 1.7976931348623157e308)
    px_ = lx + dt * ((-a * un0 + ly * un1) + state.gd[cam, 0])
    py_ = ly + dt * ((-b * un0 - lx * un1) + state.gd[cam, 1])
    px_ = bound if px_ > bound else (-bound if px_ < -bound else px_)
    py_ = bound if py_ > bound else (-bound if py_ < -bound else py_)
    return px_, py_


@numba.njit(cache=True)
def _local_group(fresh, px_, py_, gate, gate0, link_factor, kk, cw_, gw):  # pragma: no cover - compiled
    """``tracker._local_group``: the followed robot's group among the C eligible points nearest its prediction.

    Writes ``gw.cand[:n]`` (nearest first, ties by index), ``gw.cand_d`` and ``gw.group``; returns n.
    """
    px, py, ok, inlier = cw_.px, cw_.py, cw_.ok, cw_.inlier
    K, C = px.shape[0], min(gw.cand.shape[0], px.shape[0])
    elig, dist_p, cand, cand_d, group = gw.elig, gw.dist_p, gw.cand, gw.cand_d, gw.group
    pxd, pyd = px.dtype.type(px_), px.dtype.type(py_)
    n_el = 0                                               # the eligible points, in index order
    for i in range(K):
        elig[n_el] = i
        n_el += ok[i] if fresh else (ok[i] & (not inlier[i]))
    best_j, best_d = 0, np.inf
    if not fresh:
        _distances(px, py, pxd, pyd, dist_p)
        for q in range(n_el):
            i = elig[q]
            d = np.float64(dist_p[i])
            if d < best_d:
                best_j, best_d = i, d
    near = best_d < gate
    if fresh:
        ax, ay = pxd, pyd
    else:
        ax, ay = px[best_j], py[best_j]
    _distances(px, py, ax, ay, dist_p)
    n_real = 0                                             # the C nearest eligible points, ties by index
    for q in range(n_el):
        i = elig[q]
        v = np.float64(dist_p[i])
        if n_real < C:
            pos = n_real
            n_real += 1
        elif _float_lt(v, cand_d[C - 1]):
            pos = C - 1
        else:
            continue
        while pos > 0 and _float_lt(v, cand_d[pos - 1]):
            cand_d[pos] = cand_d[pos - 1]
            cand[pos] = cand[pos - 1]
            pos -= 1
        cand_d[pos] = v
        cand[pos] = i
    radius = gate if fresh else np.float64(px.dtype.type(gate0))
    group[:] = False
    if n_real > 0 and (fresh or near):
        if fresh:
            for r in range(n_real):
                group[r] = cand_d[r] < radius
        else:
            _link_group(n_real, radius, link_factor, kk, px, py, gw)
    return n_real


@numba.njit(cache=True)
def _link_group(n_real, radius, link_factor, kk, px, py, gw):  # pragma: no cover - compiled
    """The anchor's (candidate 0's) component of links up to LINK_FACTOR x the median distance to the
    LINK_NEIGHBOUR-th nearest candidate, within ``radius``: ``gw.group`` (``segmentation`` proximity)."""
    cand, cand_d, dcc, kth, low, seen, stack = gw.cand, gw.cand_d, gw.dcc, gw.kth, gw.low, gw.seen, gw.stack
    for r in range(n_real):
        gw.cx[r], gw.cy[r] = px[cand[r]], py[cand[r]]
    _pair_distances(gw.cx, gw.cy, n_real, dcc)
    exact = kk == 2 and _third_nearest(dcc, n_real, gw.l012, kth)
    if not exact:                                       # a NaN distance: insertion into a sorted list
        for r in range(n_real):
            cnt = 0
            for s_ in range(n_real):
                if s_ != r:
                    v = np.float64(dcc[r, s_])
                    if cnt <= kk:                       # insert into the short sorted list
                        pos = cnt
                        cnt += 1
                    elif v < low[kk]:
                        pos = kk
                    else:
                        continue
                    while pos > 0 and low[pos - 1] > v:
                        low[pos] = low[pos - 1]
                        pos -= 1
                    low[pos] = v
            kth[r] = low[kk] if cnt > kk else np.inf
    link = link_factor * _masked_quantile(kth[:n_real], gw.all_c, 0.5, 0.0, gw.row_buf)
    link_t = px.dtype.type(link)
    seen[:n_real] = False
    seen[0] = True
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        r = stack[top]
        for s_ in range(n_real):
            if not seen[s_] and dcc[r, s_] <= link_t:
                seen[s_] = True
                stack[top] = s_
                top += 1
    for r in range(n_real):
        gw.group[r] = seen[r] and cand_d[r] < radius


@numba.njit(cache=True)
def _rigid_check(pts, cam, n_real, tau2, zg, rigid_factor, ridge_floor, tiny, cw_, gw, rw):  # pragma: no cover
    """``tracker._rigid_check``: drop the group's points one rigid planar motion per frame does not explain."""
    m = cw_.fmask.shape[0]
    midx, midy, group, cand, inter, A, rhs, theta = cw_.midx, cw_.midy, gw.group, gw.cand, rw.inter, rw.A, rw.rhs, \
        rw.theta
    for j in range(m):
        if not cw_.fmask[j]:                           # the residual below reads valid frames only
            continue
        normal = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # G^T f and G^T G (symmetric: x y is
        for r in range(n_real):                                # y x), summed in registers, rows in order
            if group[r]:
                i = cand[r]
                x, y = np.float64(midx[j, i]), np.float64(midy[j, i])
                a, b, c = _interaction(x, y, zg)
                inter[r, j, 0], inter[r, j, 1], inter[r, j, 2] = a, b, c
                f0, f1 = np.float64(pts[cam, i, 2 + 2 * j]), np.float64(pts[cam, i, 3 + 2 * j])
                normal = _add_row(normal, a, b, -y, f0)         # the two rows of the 2 x 3 G
                normal = _add_row(normal, b, c, x, f1)
        h0, h1, h2, s00, s01, s02, s11, s12, s22 = normal
        A[0, 0], A[0, 1], A[0, 2] = s00, s01, s02
        A[1, 0], A[1, 1], A[1, 2] = s01, s11, s12
        A[2, 0], A[2, 1], A[2, 2] = s02, s12, s22
        rhs[0], rhs[1], rhs[2] = h0, h1, h2
        trace = A[0, 0] + A[1, 1] + A[2, 2]
        ridge = ridge_floor * trace + tiny
        for q1 in range(3):
            A[q1, q1] += ridge
        _solve3(A, rhs, theta[j])
    limit = rigid_factor * tau2
    for r in range(n_real):
        if group[r]:
            i = cand[r]
            res = 0.0
            for j in range(m):
                if cw_.fmask[j]:
                    x, y = np.float64(midx[j, i]), np.float64(midy[j, i])
                    a, b, c = inter[r, j, 0], inter[r, j, 1], inter[r, j, 2]
                    t0, t1, t2 = theta[j, 0], theta[j, 1], theta[j, 2]
                    r0 = np.float64(pts[cam, i, 2 + 2 * j]) - (a * t0 + b * t1 - y * t2)
                    r1 = np.float64(pts[cam, i, 3 + 2 * j]) - (b * t0 + c * t1 + x * t2)
                    res += r0 * r0 + r1 * r1
            group[r] = res < limit


@numba.njit(cache=True)
def _estimates(pts, cam, fresh, cue, px_, py_, n_real, min_group, zg, state, cw_, gw, out):  # pragma: no cover
    """``tracker._estimates``: the group's pixel and flow, own motion on the static points but the group (eq. 14),
    G d by eq. (15); the camera's state and outputs written (its last values kept where it is lost)."""
    m, K = cw_.fmask.shape[0], cw_.ok.shape[0]
    px, py, inlier_w, Mt, idx = cw_.px, cw_.py, cw_.inlier_w, cw_.Mt, gw.elig
    size = 0
    sx = sy = fx = fy = 0.0
    for i in range(K):
        inlier_w[i] = cw_.inlier[i] and cw_.ok[i]
    for r in range(n_real):
        if gw.group[r]:
            i = gw.cand[r]
            size += 1
            sx += np.float64(px[i])
            sy += np.float64(py[i])
            fx += np.float64(pts[cam, i, 2 + 2 * (m - 1)])
            fy += np.float64(pts[cam, i, 3 + 2 * (m - 1)])
            inlier_w[i] = False
    valid = size >= min_group
    given = fresh and cue and not valid
    valid = valid or given
    nn = max(size, 1)
    pix0, pix1 = (px_, py_) if given else (sx / nn, sy / nn)
    fl0, fl1 = fx / nn, fy / nn
    count = 0
    for i in range(K):                                 # the static points, in index order
        idx[count] = i
        count += inlier_w[i]
    s1, s2, s3, s4, s5 = _frame_sums(Mt, 6 * (m - 1), idx, count)
    o0, o1, sok = _solve_sums(0.0, s1, s2, s3, s4, s5, 0.0)
    own_ok = sok and np.isfinite(o0) and np.isfinite(o1) and not fresh
    if not own_ok:
        if fresh:
            o0, o1 = 0.0, 0.0
        else:
            o0, o1 = state.own[cam, 0], state.own[cam, 1]
    a, b, c = _interaction(pix0, pix1, zg)
    g0 = fl0 - (-a * o0 + pix1 * o1)
    g1 = fl1 - (-b * o0 - pix0 * o1)
    valid = valid and (fresh or own_ok)
    state.own[cam, 0], state.own[cam, 1] = o0, o1
    if valid:
        state.pred[cam, 0], state.pred[cam, 1] = pix0, pix1
        state.lost[cam] = 0
        state.flow[cam, 0], state.flow[cam, 1] = fl0, fl1
        state.gd[cam, 0], state.gd[cam, 1] = g0, g1
    else:
        state.pred[cam, 0], state.pred[cam, 1] = px_, py_
        state.lost[cam] += 1
    for d_ in range(2):
        out.pixel[cam, d_] = state.pred[cam, d_] if np.isfinite(state.pred[cam, d_]) else 0.0
        out.flow[cam, d_] = state.flow[cam, d_] if np.isfinite(state.flow[cam, d_]) else 0.0
        out.own_motion[cam, d_] = state.own[cam, d_] if np.isfinite(state.own[cam, d_]) else 0.0
        out.leader_term[cam, d_] = state.gd[cam, d_] if np.isfinite(state.gd[cam, d_]) else 0.0
    out.valid[cam] = valid


@numba.njit(cache=True, nogil=True)
def pipeline_update(pts, frames, cue_valid, draws, keys, draw_count, pred, flow, own, gd, lost, u_last, frames_last,
                    inlier_share, noise_var, z_ground, dt, gate, min_group_size, candidates, warm_hypotheses,
                    chi_inlier, chi_quantile, chi_median, quantile, pair_ridge, refit_ridge, n_refits, ridge_floor,
                    tiny, score_points, link_factor, link_neighbour, widening, cap, rigid_factor, warm_keep,
                    scale_growth, pred_bound, pixel, flow_out, own_motion, leader_term, valid,
                    counts):  # pragma: no cover - compiled
    """:func:`update_cameras` with every argument flat, in the order of the named tuples' fields.

    The per-camera inputs (``keys``, ``draw_count (B,)`` uint64: where not empty, every camera's
    draws are made here first, :func:`keyed_draws` into ``draws``, else ``draws`` are given), then
    :class:`~omniform_env.perception.tracker.PipelineState`'s arrays,
    :class:`~omniform_env.perception.tracker.PipelineSettings`' and
    :class:`~omniform_env.perception.tracker.PipelineConstants`' values, then
    :class:`~omniform_env.perception.tracker.PipelineOutputs`' arrays and ``counts``. The entry
    point called from Python: numba types a tuple argument in Python on every call (several
    microseconds for these four), arrays and numbers in C.
    """
    if keys.shape[0] > 0:
        keyed_draws(keys, draw_count, draws)
    update_cameras(pts, frames, cue_valid, draws,
                   PipelineState(pred, flow, own, gd, lost, u_last, frames_last, inlier_share, noise_var),
                   PipelineSettings(z_ground, dt, gate, min_group_size, candidates, warm_hypotheses, chi_inlier,
                                    chi_quantile, chi_median),
                   PipelineConstants(quantile, pair_ridge, refit_ridge, n_refits, ridge_floor, tiny, score_points,
                                     link_factor, link_neighbour, widening, cap, rigid_factor, warm_keep, scale_growth,
                                     pred_bound),
                   PipelineOutputs(pixel, flow_out, own_motion, leader_term, valid), counts)


@numba.njit(cache=True, nogil=True)
def update_cameras(pts, frames, cue_valid, draws, state, settings, consts, out, counts):  # pragma: no cover
    """One :meth:`VisionPipeline.update` after its cue (see the module docstring); ``state`` updated in place.

    ``pts (B, K, 2 + 2m + 1)`` float32 or float64; ``frames (B,)``; ``cue_valid (B,)``;
    ``draws (B, T, 2)`` (warm pairs first); ``state``: :class:`~omniform_env.perception.tracker.PipelineState`
    (per camera); ``settings``: :class:`~omniform_env.perception.tracker.PipelineSettings`; ``consts``:
    :class:`~omniform_env.perception.tracker.PipelineConstants`; ``out``:
    :class:`~omniform_env.perception.tracker.PipelineOutputs` (per camera). ``counts (3,)``: warm, cold,
    refit_cold. Stages, each the twin of the NumPy pipeline's step of the same name: the moments,
    the consensus, the prediction, the local group, the rigid check, the estimates.
    """
    B, K = pts.shape[0], pts.shape[1]
    m = state.u_last.shape[1]
    C = min(settings.candidates, K)
    kk = min(consts.link_neighbour - 1, max(C - 1, 0))
    cw_, cw, gw, rw = _work_arrays(K, m, draws.shape[1], C, kk, pts)
    half = pts.dtype.type(0.5 * settings.dt)
    one, halfz = pts.dtype.type(1.0), pts.dtype.type(0.5)
    inv_z = pts.dtype.type(1.0 / settings.z_ground)
    for cam in range(B):
        fr = frames[cam]
        fresh = fr == 0
        D = 0
        for j in range(m):
            cw_.fmask[j] = j >= m - fr
            if cw_.fmask[j]:
                D += 2
        _moments(pts, cam, cw_.fmask, half, one, halfz, inv_z, cw_.ok, cw_.keep, cw_.px, cw_.py, cw_.bx, cw_.by,
                 cw_.flx, cw_.fly, cw_.midx, cw_.midy, cw_.Mt)
        tau2 = _camera_consensus(cam, fr, D, cue_valid[cam], draws[cam], state, settings, consts, cw_, cw, counts)
        px_, py_ = _predict(cam, fresh or cue_valid[cam], state, cw_.u, settings.z_ground, settings.dt,
                            consts.pred_bound)
        gate = np.float64(pts.dtype.type(settings.gate * min(1.0 + consts.widening * state.lost[cam], consts.cap)))
        n_real = _local_group(fresh, px_, py_, gate, settings.gate, consts.link_factor, kk, cw_, gw)
        if not fresh:
            _rigid_check(pts, cam, n_real, tau2, settings.z_ground, consts.rigid_factor, consts.ridge_floor,
                         consts.tiny, cw_, gw, rw)
        _estimates(pts, cam, fresh, cue_valid[cam], px_, py_, n_real, settings.min_group_size, settings.z_ground,
                   state, cw_, gw, out)
