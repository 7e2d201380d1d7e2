"""Compiled kernels of the sensor's per-frame work (numba, the default backend: omniform_env.backend).

Each kernel does, for one camera at a time, what :class:`~.sensor.FeatureSensor`'s
NumPy code does for a block of cameras at once, in the same floating-point
operations in the same order, so its results are the same bit for bit (tested in
``tests/test_kernels.py`` against the NumPy path, which stays the reference).
Transcendental functions (the poses' cosines and sines, the noise's Box-Muller)
stay in NumPy: NumPy's SIMD versions and the C library's round differently in the
last bit. The kernels exist because at one world a frame is about a hundred small
NumPy calls (call overhead), and at a thousand worlds several passes over
arrays of millions of points (memory traffic); a kernel makes one pass.

The kernels use NumPy's error model (``error_model="numpy"``): a division by zero gives
inf or NaN, as NumPy does, instead of raising. That also lets the compiler run the
branch-free passes over a camera's points several points at once (SIMD), which changes
no bit: +, -, *, / and sqrt are correctly rounded whatever the vector width.

Loops run over cameras; each camera writes only its own rows, and the per-frame kernels
release the GIL, so :class:`~.sensor.FeatureSensor` may run blocks of worlds on several
threads (``OMNIFORM_ENV_THREADS``) with the same result bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from ..extras import require

numba = require("numba", "fast")

__all__ = ["next_frames", "camera_cells", "change_cells", "measure_frame", "store_frame", "assign_rows", "track_rows",
           "update_rows", "assemble_rows", "mix_word"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11, _S32 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11), np.uint64(32)
_LOW32 = np.uint64(0xFFFFFFFF)
_TURN32 = np.float32(2.0 * np.pi * 2.0 ** -32)


@numba.njit(cache=True, error_model="numpy", inline="always")
def mix_word(x):  # pragma: no cover - compiled
    """:func:`.noise.mix` (splitmix64's finaliser on ``x + golden``) of one uint64, compiled (the same bits)."""
    z = x + _GOLDEN
    z ^= z >> _S30
    z *= _M1
    z ^= z >> _S27
    z *= _M2
    z ^= z >> _S31
    return z


@numba.njit(cache=True, error_model="numpy")
def _argsort_uniform(key, n, bucket, start, order, sorted_key):  # pragma: no cover - compiled
    """``order[:n] = np.argsort(key[:n])`` for distinct keys in [0, 1), in linear expected time (a bucket sort).

    The keys go into 4 n buckets, then one insertion pass puts the few that share a
    bucket in order (its inner loop rarely runs, so its branch is predictable).
    ``bucket (>= n,)``, ``start (>= 4 n + 1,)``, ``sorted_key (>= n,)``: work arrays.
    """
    nb = 4 * n
    start[:nb + 1] = 0
    for i in range(n):
        b = min(int(key[i] * nb), nb - 1)
        bucket[i] = b
        start[b + 1] += 1
    for b in range(nb):
        start[b + 1] += start[b]
    for i in range(n):
        b = bucket[i]
        q = start[b]
        order[q] = i
        sorted_key[q] = key[i]
        start[b] = q + 1
    for i in range(1, n):
        v = sorted_key[i]
        if sorted_key[i - 1] > v:
            o = order[i]
            j = i
            while j > 0 and sorted_key[j - 1] > v:
                order[j] = order[j - 1]
                sorted_key[j] = sorted_key[j - 1]
                j -= 1
            order[j] = o
            sorted_key[j] = v


@numba.njit(cache=True, error_model="numpy", inline="always")
def _uniform(word):
    """:func:`.noise.uniform` of one word: U[0, 1) from its top 53 bits."""
    return np.float64(word >> _S11) * 2.0 ** -53


@numba.njit(cache=True, error_model="numpy", inline="always")
def _box_muller_inputs(word):
    """What :func:`.noise.normal_pair` takes the log and the cosine and sine of: ``(1 - u, angle)``."""
    return 1.0 - np.float64(word >> _S32) * 2.0 ** -32, np.float32(word & _LOW32) * _TURN32


@numba.njit(cache=True, error_model="numpy")
def next_frames(step_count, last_step, frames, m, moved):  # pragma: no cover - compiled
    """Which worlds stepped since the last frame (``moved (W,)``), counted; their frames and steps advanced.

    ``frames[w]`` becomes ``min(frames[w] + 1, m)`` and ``last_step[w]`` the world's
    ``step_count[w]`` where it moved (``FeatureSensor.measure``).
    """
    n = 0
    for w in range(step_count.shape[0]):
        mv = step_count[w] != last_step[w]
        moved[w] = mv
        if mv:
            frames[w] = min(frames[w] + 1, m)
            last_step[w] = step_count[w]
            n += 1
    return n


@numba.njit(cache=True, error_model="numpy", nogil=True)
def camera_cells(poses, follower_index, cell, old_base, old_head, S, fresh, base, head):  # pragma: no cover - compiled
    """Each camera's floor cell and each world's new ring slot (``FeatureSensor._record_block``).

    ``poses (n, N, 3)``; ``old_base (n, F, 2)`` the cells of the last frame, ``old_head (n,)``
    its slots. Writes ``base (n, F, 2)`` = ``floor(xy / cell)`` and ``head (n,)``: 0 when
    ``fresh``, else the next slot of a ring of ``S``. Returns how many cameras changed cell.
    """
    n, F = base.shape[0], base.shape[1]
    moved = 0
    for w in range(n):
        head[w] = 0 if fresh else (old_head[w] + 1) % S
        for f in range(F):
            j = follower_index[f]
            bx = np.int64(math.floor(poses[w, j, 0] / cell))
            by = np.int64(math.floor(poses[w, j, 1] / cell))
            base[w, f, 0], base[w, f, 1] = bx, by
            if bx != old_base[w, f, 0] or by != old_base[w, f, 1]:
                moved += 1
    return moved


@numba.njit(cache=True, error_model="numpy", nogil=True)
def change_cells(worlds, base, old_base, fresh, key, offsets, offset_index, box, cell, robot_ids, off_jitter,
                 off_priority, run, hist, floor_xy, point_hash, priority, by_priority,
                 row_point):  # pragma: no cover - compiled
    """The cameras that moved to another floor cell: their tracks re-indexed and their new floor features.

    ``FeatureSensor._shift_tracks`` and ``_refresh_floor`` for the cameras of worlds ``worlds (n,)``
    whose cell ``base (n, F, 2)`` differs from ``old_base (n, F, 2)``, or for every camera when
    ``fresh`` (after a reset: the robots' points are hashed too and no track is kept). Track j of
    the new cell is the one at offset ``offsets[j] + shift`` of the old cell (``offset_index``,
    ``box``: the dense table from cell offset to index), a zero run where that offset is not kept.
    Each floor feature's position, hash and priority are :func:`.scene.floor_features` and
    :func:`.noise.hash_keys` of (world ``key``, cell) and (key, camera, feature); ``by_priority``
    holds each moved camera's points by increasing priority. ``row_point (W, F, K)``: the point each
    track slot holds (``(0, F, K)``: shuffled rows, none), its floor feature re-indexed too, -2 where it
    left the disk. Returns how many cameras moved.
    """
    n, F = base.shape[0], base.shape[1]
    Pf = offsets.shape[0]
    P = point_hash.shape[2]
    S = hist.shape[2]
    old_run = np.empty(Pf, run.dtype)
    old_hist = np.empty((S, Pf, 2), np.float32)
    bucket = np.empty(P, np.int64)
    start = np.empty(4 * P + 1, np.int64)
    order = np.empty(P, np.int64)
    sorted_key = np.empty(P)
    changed = 0
    for cam in range(n * F):
        i, f = cam // F, cam % F
        sx, sy = base[i, f, 0] - old_base[i, f, 0], base[i, f, 1] - old_base[i, f, 1]
        if not fresh and sx == 0 and sy == 0:
            continue
        changed += 1
        w = worlds[i]
        if not fresh:                                 # track j of the new cell: the old one at offset j + shift
            for j in range(Pf):
                old_run[j] = run[w, f, j]
            for s in range(S):
                for j in range(Pf):
                    old_hist[s, j, 0], old_hist[s, j, 1] = hist[w, f, s, j, 0], hist[w, f, s, j, 1]
            for j in range(Pf):
                ox, oy = offsets[j, 0] + sx, offsets[j, 1] + sy
                o = offset_index[ox + box, oy + box] if abs(ox) <= box and abs(oy) <= box else -1
                src = max(o, 0)
                run[w, f, j] = old_run[src] if o >= 0 else 0
                for s in range(S):
                    hist[w, f, s, j, 0], hist[w, f, s, j, 1] = old_hist[s, src, 0], old_hist[s, src, 1]
            if row_point.shape[0] > 0:                # the rows' floor features by their new index
                for k in range(row_point.shape[2]):
                    p = row_point[w, f, k]
                    if 0 <= p < Pf:
                        ox, oy = offsets[p, 0] - sx, offsets[p, 1] - sy
                        o = offset_index[ox + box, oy + box] if abs(ox) <= box and abs(oy) <= box else -1
                        row_point[w, f, k] = o if o >= 0 else -2
        hk = mix_word(np.uint64(key[w]))              # hash_keys(key, ...): its first step
        hkf = mix_word(hk ^ np.uint64(f))             # hash_keys(key, camera, ...)
        bx, by = base[i, f, 0], base[i, f, 1]
        for j in range(Pf):                           # the floor feature of each cell within reach
            cx, cy = bx + offsets[j, 0], by + offsets[j, 1]
            cell_hash = mix_word(mix_word(hk ^ np.uint64(cx)) ^ np.uint64(cy))
            word = mix_word(cell_hash + off_jitter)
            floor_xy[w, f, 0, j] = (np.float64(cx) + np.float64(word >> _S32) * 2.0 ** -32) * cell
            floor_xy[w, f, 1, j] = (np.float64(cy) + np.float64(word & _LOW32) * 2.0 ** -32) * cell
            h = mix_word(hkf ^ cell_hash)
            point_hash[w, f, j] = h
            priority[w, f, j] = _uniform(mix_word(h + off_priority))
        if fresh:
            for q in range(P - Pf):                   # the robots' points
                h = mix_word(hkf ^ robot_ids[q])
                point_hash[w, f, Pf + q] = h
                priority[w, f, Pf + q] = _uniform(mix_word(h + off_priority))
        _argsort_uniform(priority[w, f], P, bucket, start, order, sorted_key)
        for j in range(P):
            by_priority[w, f, j] = order[j]
    return changed


@numba.njit(cache=True, error_model="numpy", nogil=True)
def measure_frame(floor_xy, poses, cos_t, sin_t, follower_index, body_x, body_y, robot_of_point, owner,
                  own, not_self, z, r_min, r_max, range_limit2, radius, low, cand_low, cand_high,
                  point_hash, step, dropout, outlier_fraction, off_dropout, off_noise, off_outlier,
                  # pragma: no cover - compiled; tested against the NumPy path
                  off_error, off_order, worlds, order_key, px, py, where, one_minus_u, angle, bad):
    """One frame of every camera up to the noise's transcendental functions: eq. (1) images and the draws.

    ``floor_xy (n, F, 2, Pf)``; ``poses (n, N, 3)`` with ``cos_t, sin_t (n, N)`` their headings'
    cosines and sines; ``body_x, body_y, robot_of_point (N R,)``; ``owner (P,)`` the robot a point
    is on (-1: floor); ``own (F, P)``, ``not_self (F, N)``. ``range_limit2``: squared detection
    range of floor points (inf: none). ``cand_low, cand_high``: squared centre distances between
    which a robot can hide a visible point; ``low``: the visible share of a point's distance
    behind a short body (0: a tall one). A point is seen when it is in the annulus and not
    hidden; it is measured when seen and not dropped. ``point_hash (n, F, P)``, ``step (n,)``,
    ``off_*``: the streams' word offsets. Writes each point's order key of this frame
    (:func:`assemble_rows`) into ``order_key[worlds[i]]`` of ``order_key (W, F, P)`` (none when it
    is ``(0, F, P)``: rows that are track slots).

    Writes ``px, py (n, F, P)`` the images; ``where[:M]`` the flat indices of the measured
    points; the Box-Muller inputs ``one_minus_u`` (1 - u) and ``angle`` (float32) of their pixel
    noise (entries ``:M``) and of the mismatches' position error (entries ``M:M + B``); and
    ``bad[:B]``, the mismatches (indices into ``where``). ``where``, ``bad``: room for ``n F P``
    entries, ``one_minus_u``, ``angle``: ``2 n F P`` (work arrays the caller keeps: nothing is
    allocated for Python). Returns ``(M, B)``.
    """
    n, F = floor_xy.shape[0], floor_xy.shape[1]
    Pf = floor_xy.shape[3]
    NR = body_x.shape[0]
    N = poses.shape[1]
    P = Pf + NR
    zz = z * z
    RR = radius * radius
    error_u = np.empty(n * F * P)
    error_angle = np.empty(n * F * P, np.float32)
    # per camera, in passes without branches (the compiler runs them on several points at once)
    qx = np.empty(P)
    qy = np.empty(P)
    rho2 = np.empty(P)
    annulus = np.empty(P, np.bool_)
    h = np.empty(P, np.uint64)
    ok = np.empty(P, np.bool_)
    noise_u = np.empty(P)
    noise_angle = np.empty(P, np.float32)
    ray_x = np.empty(P)
    ray_y = np.empty(P)
    dist = np.empty(P)
    mismatch = np.empty(P, np.bool_)
    ccx = np.empty(N)
    ccy = np.empty(N)
    cc2 = np.empty(N)
    crobot = np.empty(N, np.int64)
    M = 0
    B = 0
    for cam in range(n * F):
        w = cam // F
        f = cam % F
        j = follower_index[f]
        cx, cy = poses[w, j, 0], poses[w, j, 1]
        c, s = cos_t[w, j], sin_t[w, j]
        # the robots that can hide a visible point from this camera, in its frame
        nc = 0
        for k in range(N):
            if not not_self[f, k]:
                continue
            dx = poses[w, k, 0] - cx
            dy = poses[w, k, 1] - cy
            ex = c * dx + s * dy
            ey = -s * dx + c * dy
            d2 = ex * ex + ey * ey
            if d2 >= cand_low and d2 < cand_high:
                ccx[nc], ccy[nc], cc2[nc], crobot[nc] = ex, ey, d2, k
                nc += 1
        # every point in the camera frame (eq. 5): the floor's, then the robots'
        for p in range(Pf):
            dx = floor_xy[w, f, 0, p] - cx
            dy = floor_xy[w, f, 1, p] - cy
            qx[p] = c * dx + s * dy
            qy[p] = -s * dx + c * dy
        for q in range(NR):
            k = robot_of_point[q]
            ck, sk = cos_t[w, k], sin_t[w, k]
            dx = (poses[w, k, 0] + ck * body_x[q] - sk * body_y[q]) - cx
            dy = (poses[w, k, 1] + sk * body_x[q] + ck * body_y[q]) - cy
            qx[Pf + q] = c * dx + s * dy
            qy[Pf + q] = -s * dx + c * dy
        # eq. (1) images and the annulus test
        for p in range(P):
            a, b = qx[p], qy[p]
            d2 = a * a + b * b
            lam = -z + np.sqrt(d2 + zz)
            x = a / lam
            y = b / lam
            px[w, f, p] = x
            py[w, f, p] = y
            r = np.sqrt(x * x + y * y)
            rho2[p] = d2
            annulus[p] = (r >= r_min) & (r < r_max)
        # seen (in the annulus, not the camera's own body, in range) and not dropped, from this frame's hash
        sw = np.uint64(step[w])
        for p in range(P):
            hp = mix_word(point_hash[w, f, p] ^ sw)
            h[p] = hp
            drop = _uniform(mix_word(hp + off_dropout))
            ok[p] = annulus[p] & (not own[f, p]) & ((p >= Pf) | (rho2[p] < range_limit2)) & (drop >= dropout)
        if order_key.shape[0] > 0:
            keys = order_key[worlds[w], f]
            for p in range(P):
                keys[p] = _uniform(mix_word(h[p] + off_order))
        # not hidden by a robot: its body is within a radius of the ray, nearer than the point, and the point
        # not its own (evaluated for every point, used for the ones still seen)
        if nc > 0:
            for p in range(P):                        # the ray's direction and the point's ground distance
                rho = np.sqrt(rho2[p])
                scale = max(rho, 1e-12)
                ray_x[p], ray_y[p], dist[p] = qx[p] / scale, qy[p] / scale, rho
        for i in range(nc):
            ax, ay, a2, ar = ccx[i], ccy[i], cc2[i], crobot[i]
            for p in range(P):
                rho = dist[p]
                along = ray_x[p] * ax + ray_y[p] * ay
                hides = ((a2 - along * along < RR) & (along - radius < rho) & (along > -radius)
                         & ((low <= 0.0) | (along + radius > rho * low)) & (owner[p] != ar))
                ok[p] = ok[p] & (not hides)
        # the measured points' draws: pixel noise and mismatch flag (every point, then kept)
        for p in range(P):
            noise_u[p], noise_angle[p] = _box_muller_inputs(mix_word(h[p] + off_noise))
            mismatch[p] = _uniform(mix_word(h[p] + off_outlier)) < outlier_fraction
        for p in range(P):                            # written every time, counted when kept: no branch
            t = ok[p]
            where[M] = cam * P + p
            one_minus_u[M], angle[M] = noise_u[p], noise_angle[p]
            if t and mismatch[p]:                     # a mismatch's position error (rare: a predictable branch)
                bad[B] = M
                error_u[B], error_angle[B] = _box_muller_inputs(mix_word(h[p] + off_error))
                B += 1
            M += t
    one_minus_u[M:M + B] = error_u[:B]
    angle[M:M + B] = error_angle[:B]
    return M, B


@numba.njit(cache=True, error_model="numpy", nogil=True)
def store_frame(px, py, where, M, log_u, cos_a, sin_a, bad, B, noise_scale, error_scale, qstep, worlds, head, step,
                base, fresh, hist, run, ring_head, slot_step, ring_base,
                frame_count):  # pragma: no cover - compiled; tested
    """Noisy, quantised measurements of the points ``where[:M]`` into the track window, and the run counts.

    ``px, py (n, F, P)`` the frame's images; ``where`` flat indices into them (from
    :func:`measure_frame`); ``log_u, cos_a, sin_a``: the logs, cosines and sines of its
    Box-Muller inputs, taken by NumPy (the pixel noise's, then the mismatches' ``bad[:B]``); ``noise_scale,
    error_scale``: standard deviations in image units; ``qstep``: the quantisation step (0:
    none). Writes ring slot ``head[i]`` of world ``worlds[i]`` of ``hist (W, F, S, P, 2)``
    (zero where not measured) and ``run (W, F, P)``: 1 / 0 when ``fresh``, else the run so far
    (capped at m = S - 1) plus one where measured, 0 where not; ``frame_count (W,)``: one more
    frame stored in each world of ``worlds`` (:func:`update_rows`).
    """
    n, F, P = px.shape
    S = hist.shape[2]
    pxf, pyf = px.reshape(n * F * P), py.reshape(n * F * P)
    x = np.empty(M)
    y = np.empty(M)
    for i in range(M):                                # the images, gathered; then the noise in a pass that
        x[i] = pxf[where[i]]                          # runs on several points at once
        y[i] = pyf[where[i]]
    for i in range(M):
        r = np.sqrt(-2.0 * log_u[i])
        x[i] = x[i] + r * np.float64(cos_a[i]) * noise_scale
        y[i] = y[i] + r * np.float64(sin_a[i]) * noise_scale
    for k in range(B):
        i = bad[k]
        r = np.sqrt(-2.0 * log_u[M + k])
        x[i] += r * np.float64(cos_a[M + k]) * error_scale
        y[i] += r * np.float64(sin_a[M + k]) * error_scale
    if qstep > 0:
        inverse = 1.0 / qstep
        if math.frexp(qstep)[0] == 0.5 and qstep > 1e-300:   # a power of two: times its inverse, the same division
            for i in range(M):
                x[i] = np.rint(x[i] * inverse) * qstep
                y[i] = np.rint(y[i] * inverse) * qstep
        else:
            for i in range(M):
                x[i] = np.rint(x[i] / qstep) * qstep
                y[i] = np.rint(y[i] / qstep) * qstep
    cap = S - 1
    seen = np.zeros(P, np.bool_)
    i = 0                                             # the measured points, camera by camera (where is sorted)
    for cam in range(n * F):
        wb, f = cam // F, cam % F
        w = worlds[wb]
        end = (cam + 1) * P
        h = head[wb]
        slot = hist[w, f, h]
        for p in range(P):
            slot[p, 0] = 0.0
            slot[p, 1] = 0.0
            seen[p] = False
        while i < M and where[i] < end:
            p = where[i] - cam * P
            slot[p, 0] = x[i]
            slot[p, 1] = y[i]
            seen[p] = True
            i += 1
        if fresh:
            for p in range(P):
                run[w, f, p] = 1 if seen[p] else 0
        else:
            for p in range(P):
                run[w, f, p] = min(run[w, f, p], cap) + 1 if seen[p] else 0
    for i in range(n):
        w = worlds[i]
        ring_head[w] = head[i]
        frame_count[w] += 1
        slot_step[w, head[i]] = step[i]
        for f in range(F):
            ring_base[w, f, 0], ring_base[w, f, 1] = base[i, f, 0], base[i, f, 1]


@numba.njit(cache=True, error_model="numpy", nogil=True)
def assign_rows(worlds, key, step, run, frames, by_priority, row_ids, off_row, row_point,
                row_new):  # pragma: no cover - compiled; tested against the NumPy path
    """The track slots of the cameras of worlds ``worlds (n,)`` after this frame (``FeatureSensor._assign_rows``).

    ``row_point (W, F, K)``: the point each row holds, -1 free, -2 held by a floor feature that left
    the disk. A row whose track is no longer usable (``run (W, F, P) < frames (W,) + 1``) is freed
    (and takes no track before the next frame); the usable tracks without a row (the ones first in
    ``by_priority (W, F, P)`` when they outnumber the free rows) take the rows that were free, in
    point order, the free rows in the order of their keys: stream ``off_row`` of hash_keys(world
    ``key``, camera, ``row_ids[row]``) mixed with ``step (n,)``. ``row_new (W, F, K)``: set where a
    row takes a new track (:func:`update_rows` writes that row whole).
    """
    n = worlds.shape[0]
    F, P = run.shape[1], run.shape[2]
    K = row_point.shape[2]
    holds = np.empty(P, np.bool_)
    new = np.empty(P, np.bool_)
    free = np.empty(K, np.int64)
    row_key = np.empty(K)
    bucket = np.empty(K, np.int64)
    start = np.empty(4 * K + 1, np.int64)
    order = np.empty(K, np.int64)
    sorted_key = np.empty(K)
    for cam in range(n * F):
        i, f = cam // F, cam % F
        w = worlds[i]
        need = frames[w] + 1
        rows = row_point[w, f]
        for p in range(P):
            holds[p] = False
        n_free = 0
        for k in range(K):
            p = rows[k]
            if p == -1:
                free[n_free] = k
                n_free += 1
            elif p >= 0 and run[w, f, p] >= need:
                holds[p] = True
            else:                                     # lost: zero now, free from the next frame
                rows[k] = -1
        if n_free == 0:
            continue
        n_new = 0
        for p in range(P):
            t = run[w, f, p] >= need and not holds[p]
            new[p] = t
            n_new += t
        if n_new == 0:
            continue
        if n_new > n_free:                            # the new tracks of lowest priority
            c = 0
            for j in range(P):
                p = by_priority[w, f, j]
                t = new[p] and c < n_free
                new[p] = t
                c += t
        hkf = mix_word(mix_word(np.uint64(0) ^ np.uint64(key[w])) ^ np.uint64(f))   # hash_keys(key, camera, ...)
        sw = np.uint64(step[i])
        for r in range(n_free):
            row_key[r] = _uniform(mix_word(mix_word(mix_word(hkf ^ row_ids[free[r]]) ^ sw) + off_row))
        _argsort_uniform(row_key, n_free, bucket, start, order, sorted_key)
        r = 0
        for p in range(P):
            if new[p]:
                k = free[order[r]]
                rows[k] = p
                row_new[w, f, k] = True
                r += 1


@numba.njit(cache=True, error_model="numpy", inline="always")
def _mark_tracked(worlds, cam, frames, run, tracked):  # pragma: no cover - compiled
    """Camera ``cam``'s ``(w, f)`` of ``worlds``, its points' ``tracked`` flags written (measured all window long)."""
    F = run.shape[1]
    w = worlds[cam // F]
    f = cam % F
    need = frames[w] + 1
    for p in range(run.shape[2]):
        tracked[w, f, p] = run[w, f, p] >= need
    return w, f


@numba.njit(cache=True, error_model="numpy", nogil=True)
def track_rows(worlds, run, frames, row_point, hist, head, dt, first_row, out,
               tracked):  # pragma: no cover - compiled; tested against the NumPy path
    """The features rows of the cameras of worlds ``worlds (n,)``, rows being track slots (``FeatureSensor._assemble``).

    Row k of a camera holds the point ``row_point[w, f, k]`` (from :func:`assign_rows`): its current
    pixel, m flows and valid flag 1, written at ``first_row + k (2m + 3)`` of ``out (W, F, L)``;
    a row holding none (negative) is zero. The other arguments are :func:`assemble_rows`'.
    """
    W, F, P = run.shape
    K = row_point.shape[2]
    S = hist.shape[2]
    m = S - 1
    D = 2 * m + 3
    row_of = np.empty(P, np.int64)                    # the row each point holds, -1 none
    idx = np.empty(P, np.int64)                       # the points holding a row, in point order
    window = np.empty((K, 2 * S), np.float32)        # each row's window: x, y of each frame, oldest first
    keep = np.empty(2 * m)                            # 1 for the flows whose two frames are in the window, else 0
    for cam in range(worlds.shape[0] * F):
        w, f = _mark_tracked(worlds, cam, frames, run, tracked)
        row_of[:] = -1
        rows = row_point[w, f]
        for k in range(K):
            if rows[k] >= 0:
                row_of[rows[k]] = k
        nt = 0
        for p in range(P):
            idx[nt] = p
            nt += row_of[p] >= 0
        first = m - frames[w]                         # first flow slot whose two frames are in the window
        for c in range(2 * m):
            keep[c] = 0.0 if c // 2 < first else 1.0
        for k in range(S):                            # read in memory order (the ring's rows are far apart)
            s = (head[w] - m + k + S) % S
            for i in range(nt):
                p = idx[i]
                r = row_of[p]
                window[r, 2 * k] = hist[w, f, s, p, 0]
                window[r, 2 * k + 1] = hist[w, f, s, p, 1]
        o = out[w, f, first_row:first_row + K * D].reshape((K, D))      # the camera's rows
        for k in range(K):
            if rows[k] >= 0:
                o[k, 0], o[k, 1] = window[k, 2 * m], window[k, 2 * m + 1]
                for c in range(2 * m):                # flow c // 2 (frames c // 2 and c // 2 + 1), coordinate c % 2
                    o[k, 2 + c] = np.float64(window[k, c + 2] - window[k, c]) / dt * keep[c]   # a float32 difference
                o[k, D - 1] = 1.0
            else:
                for d in range(D):
                    o[k, d] = 0.0


@numba.njit(cache=True, error_model="numpy", nogil=True)
def update_rows(worlds, run, frames, row_point, row_new, hist, head, frame_count, rows_frame, dt, rows_state,
                first_row, out, tracked):  # pragma: no cover - compiled; tested against the NumPy path
    """:func:`track_rows` by updating each camera's rows of the last frame in place, then copied into ``out``.

    ``rows_state (W, F, K (2m + 3))`` (out's dtype) holds each camera's rows as of frame
    ``rows_frame[w]`` of its world (``frame_count (W,)``: frames stored so far, :func:`store_frame`).
    One frame on, a row that keeps its track (``row_point`` >= 0, ``row_new`` not set) gets the newest
    pixel, its flows move one place (the oldest goes) and the newest flow is the difference of the
    newest two pixels: the numbers :func:`track_rows` writes, bit for bit, since a flow is a pure
    function of its two frames, which stay in the window (masked flows too: the mask moves with
    them). A row with a new track (``row_new``, cleared here) is written whole from the track window,
    a row holding none is zero; every row is written whole when the state is not one frame behind
    (a first call, or a frame missed). No new frame (the same count): the rows are copied as they are.
    Writes ``rows_frame`` and ``tracked (W, F, P)``; the other arguments are :func:`track_rows`'.
    """
    W, F, P = run.shape
    K = row_point.shape[2]
    S = hist.shape[2]
    m = S - 1
    D = 2 * m + 3
    L = K * D
    keep = np.empty(2 * m)                            # 1 for the flows whose two frames are in the window, else 0
    whole_rows = np.empty(K, np.int64)                # the rows written whole, in row order
    window = np.empty((K, S, 2), np.float32)          # their tracks' windows, oldest frame first
    for cam in range(worlds.shape[0] * F):
        w, f = _mark_tracked(worlds, cam, frames, run, tracked)
        lag = frame_count[w] - rows_frame[w]
        st = rows_state[w, f].reshape((K, D))
        if lag != 0:
            whole = lag != 1
            rows = row_point[w, f]
            new = row_new[w, f]
            newest = head[w]
            first = m - frames[w]                     # first flow slot whose two frames are in the window
            for c in range(2 * m):
                keep[c] = 0.0 if c // 2 < first else 1.0
            kx, ky = keep[2 * m - 2], keep[2 * m - 1]
            slot = hist[w, f, newest]
            nw = 0
            for k in range(K):
                p = rows[k]
                if p < 0:
                    for d in range(D):
                        st[k, d] = 0.0
                elif whole or new[k]:                 # written below
                    new[k] = False
                    whole_rows[nw] = k
                    nw += 1
                else:                                 # the same track one frame on
                    x1, y1 = slot[p, 0], slot[p, 1]
                    x0, y0 = np.float32(st[k, 0]), np.float32(st[k, 1])
                    for c in range(2 * m - 2):
                        st[k, 2 + c] = st[k, 4 + c]
                    st[k, 2 * m] = np.float64(x1 - x0) / dt * kx
                    st[k, 2 * m + 1] = np.float64(y1 - y0) / dt * ky
                    st[k, 0], st[k, 1] = x1, y1
            for j in range(S):                        # the windows read slot by slot, the loads close together:
                s = (newest - m + j + S) % S          # the older slots are rarely in cache
                for i in range(nw):
                    p = rows[whole_rows[i]]
                    window[i, j, 0], window[i, j, 1] = hist[w, f, s, p, 0], hist[w, f, s, p, 1]
            for i in range(nw):
                k = whole_rows[i]
                x0, y0 = window[i, 0, 0], window[i, 0, 1]
                for j in range(m):
                    x1, y1 = window[i, j + 1, 0], window[i, j + 1, 1]
                    st[k, 2 + 2 * j] = np.float64(x1 - x0) / dt * keep[2 * j]      # a float32 difference
                    st[k, 3 + 2 * j] = np.float64(y1 - y0) / dt * keep[2 * j + 1]
                    x0, y0 = x1, y1
                st[k, 0], st[k, 1] = x0, y0
                st[k, D - 1] = 1.0
        o = out[w, f, first_row:first_row + L]
        sf = rows_state[w, f]
        for i in range(L):
            o[i] = sf[i]
        if f == F - 1:
            rows_frame[w] = frame_count[w]


@numba.njit(cache=True, error_model="numpy", nogil=True)
def assemble_rows(worlds, run, frames, order_key, by_priority, hist, head, dt, K, first_row,
                  out, tracked):  # pragma: no cover - compiled; tested against the NumPy path
    """The features rows of the cameras of worlds ``worlds (n,)`` (``FeatureSensor._assemble`` without flow noise).

    ``run (W, F, P)`` frames in a row each point was measured; ``frames (W,)`` valid flow
    frames; ``order_key (W, F, P)`` the points' order keys of the newest frame (from
    :func:`measure_frame`); ``by_priority (W, F, P)`` each camera's points by increasing
    priority; ``hist (W, F, S, P, 2)`` float32 ring of measurements, ``head (W,)`` its newest
    slot. Writes the rows of 2 + 2m + 1 numbers into ``out (W, F, L)`` from ``first_row`` on
    (row i of a camera at ``first_row + i (2m + 3)``: the K points of lowest priority among
    the tracked ones, in the order of their order keys, then zero padding) and ``tracked (W, F, P)``.
    """
    W, F, P = run.shape
    S = hist.shape[2]
    m = S - 1
    D = 2 * m + 3
    Kc = min(K, P)
    idx = np.empty(P, np.int64)                       # work arrays, shared by the cameras
    bucket = np.empty(P, np.int64)
    start = np.empty(4 * P + 1, np.int64)
    key = np.empty(P)
    sorted_key = np.empty(P)
    order = np.empty(P, np.int64)
    kept = np.empty(P, np.bool_)
    window = np.empty((P, 2 * S), np.float32)        # the kept points' window: x, y of each frame, oldest first
    keep = np.empty(2 * m)                            # 1 for the flows whose two frames are in the window, else 0
    for cam in range(worlds.shape[0] * F):
        w = worlds[cam // F]
        f = cam % F
        need = frames[w] + 1
        nt = 0
        for p in range(P):
            t = run[w, f, p] >= need
            tracked[w, f, p] = t
            kept[p] = t
            nt += t
        if nt > Kc:                                   # the Kc tracked points of lowest priority (branch free:
            c = 0                                     # about half the points are tracked)
            for j in range(P):
                p = by_priority[w, f, j]
                t = tracked[w, f, p] and c < Kc
                kept[p] = t
                c += t
        nt = 0                                        # the kept points, in point order
        for p in range(P):
            idx[nt] = p
            nt += kept[p]
        for i in range(nt):                           # kept points in point order; their order keys
            key[i] = order_key[w, f, idx[i]]
        _argsort_uniform(key, nt, bucket, start, order, sorted_key)
        first = m - frames[w]                         # first flow slot whose two frames are in the window
        for c in range(2 * m):
            keep[c] = 0.0 if c // 2 < first else 1.0
        for k in range(S):                            # copied in memory order (the ring's rows are far apart),
            s = (head[w] - m + k + S) % S             # then read in the rows' order from cache
            for i in range(nt):
                p = idx[i]
                window[i, 2 * k] = hist[w, f, s, p, 0]
                window[i, 2 * k + 1] = hist[w, f, s, p, 1]
        o = out[w, f, first_row:first_row + K * D].reshape((K, D))      # the camera's rows
        for i in range(nt):                           # row i: the kept point of rank i
            p = order[i]
            o[i, 0], o[i, 1] = window[p, 2 * m], window[p, 2 * m + 1]
            for c in range(2 * m):                    # flow c // 2 (frames c // 2 and c // 2 + 1), coordinate c % 2
                o[i, 2 + c] = np.float64(window[p, c + 2] - window[p, c]) / dt * keep[c]   # a float32 difference
            o[i, D - 1] = 1.0
        for i in range(nt, K):
            for d in range(D):
                o[i, d] = 0.0
