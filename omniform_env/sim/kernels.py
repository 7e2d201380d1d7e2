"""Compiled kernels of the world's per-step arithmetic (numba, the default backend: omniform_env.backend).

Each kernel does what :mod:`omniform_env.geometry.kinematics` and :mod:`omniform_env.geometry.camera`
do for :class:`~.world.FormationWorld`, in the same floating-point operations in the same
order, so the results are the same bit for bit (``tests/test_world_kernels.py`` checks it
against the NumPy path, which stays the reference). The float64 cosines and sines are the C
library's in both: NumPy (2.x) runs no SIMD loop of its own for them, so ``math.cos`` here is
``np.cos`` there, bit for bit (the tests compare the two paths; the sensor's float32 angles and
the logs keep NumPy's SIMD loops, in :mod:`omniform_env.vision.kernels`). A kernel replaces a few dozen small
NumPy calls (at one world: call overhead) or as many passes over the batch (at a thousand
worlds: memory traffic) with one loop.

Compiled with NumPy's error model (``error_model="numpy"``): a division by zero gives inf
or NaN, as in NumPy, instead of raising.
"""

from __future__ import annotations

import math

import numpy as np

from ..extras import require

numba = require("numba", "fast")

__all__ = ["advance_poses", "count_steps", "heading_trig", "step_world", "advance_world", "followed_view",
           "leader_inputs_of", "slot_distance", "slot_distance_at",
           "schedule_inputs", "robot_inputs", "end_followers"]

_PI = np.pi
_TWO_PI = 2.0 * np.pi


@numba.njit(cache=True, error_model="numpy")
def advance_poses(poses, inputs, h, sin_wh, cos_wh, cos_t, sin_t):  # pragma: no cover - compiled
    """One exact arc of :func:`~omniform_env.geometry.kinematics.integrate_unicycle` (``substeps=1``), in place.

    ``poses (W, N, 3)`` (overwritten), ``inputs (W, N, 2)``; ``sin_wh``, ``cos_wh``: the sine and
    cosine of ``omega h``; ``cos_t``, ``sin_t``: those of the poses' headings, all ``(W, N)``.
    """
    W, N = poses.shape[0], poses.shape[1]
    for i in range(W):
        for j in range(N):
            v = inputs[i, j, 0]
            w = inputs[i, j, 1]
            wh = w * h
            if abs(wh) < 1e-9:                          # the series of sin(wh)/w and (1 - cos(wh))/w
                s = h * (1.0 - wh * wh / 6.0)
                c = h * wh / 2.0
            else:
                s = sin_wh[i, j] / w
                c = (1.0 - cos_wh[i, j]) / w
            ct, st = cos_t[i, j], sin_t[i, j]
            poses[i, j, 0] += v * (s * ct - c * st)
            poses[i, j, 1] += v * (s * st + c * ct)
            poses[i, j, 2] = (poses[i, j, 2] + wh + _PI) % _TWO_PI - _PI


@numba.njit(cache=True, error_model="numpy")
def heading_trig(poses, cos_t, sin_t):  # pragma: no cover - compiled
    """``cos_t``, ``sin_t (W, N)``: the cosines and sines of ``poses (W, N, 3)``'s headings (``pose_trig``)."""
    W, N = cos_t.shape
    for i in range(W):
        for j in range(N):
            cos_t[i, j] = math.cos(poses[i, j, 2])
            sin_t[i, j] = math.sin(poses[i, j, 2])


@numba.njit(cache=True, error_model="numpy")
def step_world(starts, schedule, time, segment, commands, alive, dt, substeps, poses, inputs, wh, cos_t, sin_t,
               step_count, new_time, follower_index, parent, z_ground, view):  # pragma: no cover - compiled
    """One compiled ``FormationWorld.step``: every substep's inputs (:func:`robot_inputs`) and arc
    (:func:`advance_poses`), the step count and time (:func:`count_steps`), then the new headings'
    cosines and sines and what each camera sees of its followed robot (:func:`followed_view`).

    ``poses (W, N, 3)`` advanced in place; ``cos_t``, ``sin_t (W, N)``: written, the new headings'
    cosines and sines (work before); ``new_time (W,)``: the time after the step (``time``, the
    time before it, is read only); ``wh (W, N)``: work.
    """
    h = dt / substeps
    W, N = wh.shape
    sin_wh = np.empty((W, N))
    cos_wh = np.empty((W, N))
    t = np.empty(W)
    for k in range(substeps):
        for i in range(W):
            t[i] = time[i] + k * h if k else time[i]
        robot_inputs(starts, schedule, t, segment, commands, alive, h, inputs, wh)
        for i in range(W):
            for j in range(N):
                sin_wh[i, j] = math.sin(wh[i, j])
                cos_wh[i, j] = math.cos(wh[i, j])
        heading_trig(poses, cos_t, sin_t)
        advance_poses(poses, inputs, h, sin_wh, cos_wh, cos_t, sin_t)
    count_steps(step_count, dt, new_time)
    heading_trig(poses, cos_t, sin_t)
    followed_view(poses, cos_t, sin_t, follower_index, parent, z_ground, view)


@numba.njit(cache=True, error_model="numpy")
def advance_world(starts, schedule, time, segment, commands, alive, dt, substeps, poses, inputs, wh, cos_t, sin_t,
                  step_count, new_time, follower_index, parent, z_ground, view, r_min, r_max, lost, collide,
                  two_radius, reason, new):  # pragma: no cover - compiled
    """``FormationWorld.advance``: :func:`step_world`, then :func:`end_followers` on the new poses and pixels
    (``view[1]``): who ends now into ``new (W, F)``, ``alive`` and ``reason`` updated in place."""
    step_world(starts, schedule, time, segment, commands, alive, dt, substeps, poses, inputs, wh, cos_t, sin_t,
               step_count, new_time, follower_index, parent, z_ground, view)
    end_followers(view[1], r_min, r_max, lost, collide, poses, follower_index, two_radius, alive, reason, new)


@numba.njit(cache=True, error_model="numpy")
def count_steps(step_count, dt, time):  # pragma: no cover - compiled
    """``step_count (W,)`` advanced by one in place and ``time (W,)`` = ``step_count * dt`` (as NumPy's product)."""
    for i in range(step_count.shape[0]):
        step_count[i] += 1
        time[i] = np.float64(step_count[i]) * dt


@numba.njit(cache=True, error_model="numpy")
def followed_view(poses, cos_t, sin_t, follower_index, parent, z_ground, view):  # pragma: no cover - compiled
    """Each follower's followed robot in its frame (eq. 5) and its eq. (1) pixel, written to ``view[0]`` and
    ``view[1]``.

    ``poses (W, N, 3)``; ``cos_t``, ``sin_t (W, N)`` of their headings; ``view (2, W, F, 2)``.
    The operations of ``relative_position`` then ``project`` of the point at ground height.
    """
    xy, pixel = view[0], view[1]
    W, F = xy.shape[0], xy.shape[1]
    zz = z_ground * z_ground
    for i in range(W):
        for k in range(F):
            f, p = follower_index[k], parent[k]
            dx = poses[i, p, 0] - poses[i, f, 0]
            dy = poses[i, p, 1] - poses[i, f, 1]
            c, s = cos_t[i, f], sin_t[i, f]
            x = c * dx + s * dy
            y = -s * dx + c * dy
            xy[i, k, 0] = x
            xy[i, k, 1] = y
            lam = -z_ground + math.sqrt(x * x + y * y + zz)
            pixel[i, k, 0] = x / lam
            pixel[i, k, 1] = y / lam


@numba.njit(cache=True, error_model="numpy")
def leader_inputs_of(inputs, parent, xy, cos_dth, sin_dth, out):  # pragma: no cover - compiled
    """d_lf = (F_lf, omega_l) of eq. (12) (``leader_input`` with ``relative=xy``), written to ``out (W, F, 3)``.

    ``inputs (W, N, 2)``; ``xy (W, F, 2)``: the followed robots in the followers' frames;
    ``cos_dth``, ``sin_dth (W, F)``: of the heading differences theta_l - theta_f.
    """
    W, F = out.shape[0], out.shape[1]
    for i in range(W):
        for k in range(F):
            v_l = inputs[i, parent[k], 0]
            w_l = inputs[i, parent[k], 1]
            out[i, k, 0] = cos_dth[i, k] * v_l + xy[i, k, 1] * w_l
            out[i, k, 1] = sin_dth[i, k] * v_l - xy[i, k, 0] * w_l
            out[i, k, 2] = w_l


@numba.njit(cache=True, error_model="numpy")
def slot_distance(poses, follower_index, parent, rho, alpha, out):  # pragma: no cover - compiled
    """Distance of each follower to its slot (``world_error``), written to ``out (W, F)``.

    ``rho (F,)``, ``alpha (F,)``: the slots' ground distances and bearings (``rho_d``, ``alpha_d``).
    """
    W, F = out.shape[0], out.shape[1]
    for i in range(W):
        for k in range(F):
            out[i, k] = slot_distance_at(poses, follower_index, parent, rho, alpha, i, k)


@numba.njit(cache=True, error_model="numpy", inline="always")
def slot_distance_at(poses, follower_index, parent, rho, alpha, i, k):  # pragma: no cover - compiled
    """:func:`slot_distance` of follower ``k`` in world ``i`` (also the infos' ``world_error``): the slot as
    ``FormationWorld.slot_pose`` places it, in the direction theta_parent + alpha_d."""
    p, f = parent[k], follower_index[k]
    a = poses[i, p, 2] + alpha[k]
    dx = poses[i, f, 0] - (poses[i, p, 0] - rho[k] * math.cos(a))
    dy = poses[i, f, 1] - (poses[i, p, 1] - rho[k] * math.sin(a))
    return math.sqrt(dx * dx + dy * dy)


@numba.njit(cache=True, error_model="numpy")
def schedule_inputs(starts, inputs, t, segment, out):  # pragma: no cover - compiled
    """Each leader's scheduled (v, omega) at ``t (W,)`` (``FormationWorld.leader_inputs``), written to ``out (W,
    L, 2)``.

    ``starts (W, L, S)`` sorted segment start times, ``inputs (W, L, S, 2)``; ``segment (W, L)``:
    the segments in force at the last call, updated in place: moved forward a segment at a time,
    or searched from the start where that one began after ``t`` (the index a full search gives).
    """
    W, L, S = starts.shape
    for i in range(W):
        tt = t[i] + 1e-9
        for j in range(L):
            s = segment[i, j]
            if starts[i, j, s] > tt:                        # after a reset or an earlier time: search
                s = -1
                for k in range(S):
                    if starts[i, j, k] <= tt:
                        s += 1
                s = max(s, 0)
            else:
                while s + 1 < S and starts[i, j, s + 1] <= tt:
                    s += 1
            segment[i, j] = s
            out[i, j, 0] = inputs[i, j, s, 0]
            out[i, j, 1] = inputs[i, j, s, 1]


@numba.njit(cache=True, error_model="numpy")
def robot_inputs(starts, schedule, t, segment, commands, alive, h, inputs, wh):  # pragma: no cover - compiled
    """Every robot's (v, omega) for a substep (``FormationWorld.step``), into ``inputs (W, N, 2)``.

    Leaders first (:func:`schedule_inputs` at ``t (W,)``), then the followers' ``commands (W, F, 2)``,
    zero where not ``alive (W, F)``. Also writes ``wh (W, N)`` = omega h.
    """
    W, L = starts.shape[0], starts.shape[1]
    F = commands.shape[1]
    schedule_inputs(starts, schedule, t, segment, inputs[:, :L])
    for i in range(W):
        for k in range(F):
            live = alive[i, k]
            inputs[i, L + k, 0] = commands[i, k, 0] if live else 0.0
            inputs[i, L + k, 1] = commands[i, k, 1] if live else 0.0
        for j in range(L + F):
            wh[i, j] = inputs[i, j, 1] * h


@numba.njit(cache=True, error_model="numpy")
def end_followers(pixel, r_min, r_max, lost, collide, poses, follower_index, two_radius, alive, reason,
                  new):  # pragma: no cover - compiled
    """``FormationWorld.update_terminations``: flags, in place, who ends now.

    ``pixel (W, F, 2)``; ``lost``: whether leaving the annulus ends a follower; ``collide``: whether
    a collision does (``FormationWorld.collisions``: a follower's centre nearer than ``two_radius``
    to another robot's, ``poses (W, N, 3)``, the distance as :func:`~omniform_env.numerics.norm2`).
    Writes ``new (W, F)``; updates ``alive`` and ``reason`` (codes 1 lost at the horizon, 2 in the
    blind disk, 3 collision, as in ``world.py``).
    """
    W, F = alive.shape
    N = poses.shape[1]
    for i in range(W):
        for k in range(F):
            x, y = pixel[i, k, 0], pixel[i, k, 1]
            r = math.sqrt(x * x + y * y)
            code = 0
            if lost:
                if r >= r_max:
                    code = 1
                if r < r_min:
                    code = 2
            if collide:
                f = follower_index[k]
                for j in range(N):
                    if j != f:
                        dx = poses[i, f, 0] - poses[i, j, 0]
                        dy = poses[i, f, 1] - poses[i, j, 1]
                        if math.sqrt(dx * dx + dy * dy) < two_radius:
                            code = 3
            n = alive[i, k] and code > 0
            new[i, k] = n
            if n:
                reason[i, k] = code
                alive[i, k] = False
