"""Compiled kernels of the environment's step (numba, the default backend: omniform_env.backend).

:func:`oracle_summary` does what :class:`~.modes.OracleObservation`'s NumPy code does
(eq. 12's two terms by ``image_velocity_terms``, the annulus test, then
:func:`~.layouts.summary_vector`); :func:`applied_actions` and :func:`linear_reward` what
:meth:`~.batch.FormationBatch.step` does to the actions and for the (default) linear
reward. Each in the same floating-point operations in the same order, so observations
and rewards are the same bit for bit (``tests/test_world_kernels.py``).

Compiled with NumPy's error model (``error_model="numpy"``): a division by zero gives inf
or NaN, as in NumPy, instead of raising.
"""

from __future__ import annotations

import math

import numpy as np

from ..extras import require
from ..sim.kernels import slot_distance_at
from .layouts import HEADER_FIELDS, SUMMARY_FIELDS

numba = require("numba", "fast")

__all__ = ["oracle_summary", "estimates_summary", "SUMMARY_STARTS", "begin_step", "applied_actions", "linear_reward",
           "episode_ends", "end_step",
           "info_table", "features_header",
           "HEADER_STARTS"]

# where each header field of the features observation starts, in the order features_header writes them
HEADER_STARTS = np.array([HEADER_FIELDS[k].start for k in ("desired", "last_command", "cue", "cue_valid", "frames")],
                         dtype=np.int64)
# where each summary field starts, in the order oracle_summary writes them
SUMMARY_STARTS = np.array([SUMMARY_FIELDS[k].start for k in
                           ("pixel", "flow", "own_motion", "desired", "error", "leader_term", "valid", "last_command")],
                          dtype=np.int64)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _write_summary(o, starts, x, y, f0, f1, m0, m1, xd, yd, g0, g1, valid, c0, c1):  # pragma: no cover - compiled
    """One follower's summary row ``o (15,)`` float32 (:func:`~.layouts.summary_vector`'s fields, each cast once)."""
    o[starts[0]], o[starts[0] + 1] = x, y
    o[starts[1]], o[starts[1] + 1] = f0, f1
    o[starts[2]], o[starts[2] + 1] = m0, m1
    o[starts[3]], o[starts[3] + 1] = xd, yd
    o[starts[4]], o[starts[4] + 1] = x - xd, y - yd
    o[starts[5]], o[starts[5] + 1] = g0, g1
    o[starts[6]] = 1.0 if valid else 0.0
    o[starts[7]], o[starts[7] + 1] = c0, c1


@numba.njit(cache=True, error_model="numpy")
def oracle_summary(pixel, inputs, follower_index, d, desired, z_ground, r_min, r_max, starts, out):  # pragma: no cover
    """The oracle's summary ``out (W, F, 15)`` float32 of pixels ``(W, F, 2)``, inputs ``(W, N, 2)``, d_lf ``(W,
    F, 3)``.

    ``desired (F, 2)``; ``starts``: :data:`SUMMARY_STARTS`.
    """
    W, F = pixel.shape[0], pixel.shape[1]
    for i in range(W):
        for k in range(F):
            x, y = pixel[i, k, 0], pixel[i, k, 1]
            u0, u1 = inputs[i, follower_index[k], 0], inputs[i, follower_index[k], 1]
            d0, d1, d2 = d[i, k, 0], d[i, k, 1], d[i, k, 2]
            z = 0.5 * (x * x + y * y - 1.0)
            s = z / (z_ground * (1.0 + z))
            a = s * (1.0 + z - x * x)
            b = -s * x * y
            c = s * (1.0 + z - y * y)
            hu0 = -a * u0 + y * u1
            hu1 = -b * u0 - x * u1
            gd0 = a * d0 + b * d1 - y * d2
            gd1 = b * d0 + c * d1 + x * d2
            r = math.sqrt(x * x + y * y)
            _write_summary(out[i, k], starts, x, y, hu0 + gd0, hu1 + gd1, u0, u1, desired[k, 0], desired[k, 1], gd0,
                           gd1, (r >= r_min) and (r < r_max), u0, u1)


@numba.njit(cache=True, error_model="numpy")
def begin_step(step_count, num_steps, discarded, actions, alive, bound, scale, out, scaled,
               was_alive):  # pragma: no cover - compiled
    """``FormationBatch.step``'s checks and actions before the world steps, in one pass.

    Returns ``(over, bad)``: the first world whose episode has truncated (``step_count (W,) >=
    num_steps``, unless ``discarded (W,)``, or ``(0,)`` for none, flags it), and :func:`applied_actions`'
    index of the first live entry that is not finite, each -1 for none (the caller raises; when a
    world has truncated nothing else is written). Else :func:`applied_actions` into ``out`` and
    ``scaled``, and ``was_alive (W, F)`` = ``alive``.
    """
    W = step_count.shape[0]
    for i in range(W):
        if step_count[i] >= num_steps and not (discarded.shape[0] > 0 and discarded[i]):
            return i, -1
    bad = applied_actions(actions, alive, bound, scale, out, scaled)
    was_alive[:] = alive
    return -1, bad


@numba.njit(cache=True, error_model="numpy")
def applied_actions(actions, alive, bound, scale, out, scaled):  # pragma: no cover - compiled
    """``FormationBatch.step``'s checked actions clipped to +-``bound``, zero for ended followers, into ``out``.

    ``actions``, ``out``, ``scaled``: ``(W, F, 2)`` float64; ``alive (W, F)``; ``scaled`` = ``out``
    times ``scale (2,)`` (the commands). Returns the flat index of the first live entry that is
    not finite (the caller raises), or -1.
    """
    W, F = alive.shape
    for i in range(W):
        for k in range(F):
            for d in range(2):
                v = actions[i, k, d]
                if alive[i, k]:
                    if not np.isfinite(v):
                        return (i * F + k) * 2 + d
                    out[i, k, d] = min(max(v, -bound), bound)
                else:
                    out[i, k, d] = 0.0
                scaled[i, k, d] = out[i, k, d] * scale[d]
    return -1


@numba.njit(cache=True, error_model="numpy", inline="always")
def _image_error(pixel, desired, i, k):  # pragma: no cover - compiled
    """``|pixel[i, k] - desired[k]|``, as :func:`~omniform_env.numerics.norm2` (the reward's and the infos')."""
    e0 = pixel[i, k, 0] - desired[k, 0]
    e1 = pixel[i, k, 1] - desired[k, 1]
    return math.sqrt(e0 * e0 + e1 * e1)


@numba.njit(cache=True, error_model="numpy")
# pragma: no cover
def linear_reward(pixel, desired, actions, ended, was_alive, effort_weight, termination_penalty, out):
    """The reward of a ``linear`` error shape without precision bonus (``FormationBatch.step``), into ``out (W, F)``.

    ``-|e| - effort_weight |a|^2 - termination_penalty [ends now]``, zero where the
    follower had ended before the step; ``e = pixel - desired``.
    """
    W, F = out.shape
    for i in range(W):
        for k in range(F):
            if not was_alive[i, k]:
                out[i, k] = 0.0
                continue
            a0, a1 = actions[i, k, 0], actions[i, k, 1]
            penalty = termination_penalty * (1.0 if ended[i, k] else 0.0)
            out[i, k] = -_image_error(pixel, desired, i, k) - effort_weight * (a0 * a0 + a1 * a1) - penalty


@numba.njit(cache=True, error_model="numpy")
def episode_ends(step_count, num_steps, alive, running, truncated):  # pragma: no cover - compiled
    """``truncated (W,)`` = the step limit reached; ``running`` cleared where truncated or no follower is alive.

    Returns whether every world still runs (``running.all()``).
    """
    W, F = alive.shape
    every = True
    for i in range(W):
        t = step_count[i] >= num_steps
        truncated[i] = t
        any_alive = False
        for k in range(F):
            any_alive = any_alive or alive[i, k]
        running[i] = running[i] and not t and any_alive
        every = every and running[i]
    return every


@numba.njit(cache=True, error_model="numpy")
def end_step(pixel, desired, actions, ended, was_alive, effort_weight, termination_penalty, reward, step_count,
             num_steps, alive, running, truncated):  # pragma: no cover - compiled
    """:func:`linear_reward` into ``reward``, then :func:`episode_ends` (its result returned): one call."""
    linear_reward(pixel, desired, actions, ended, was_alive, effort_weight, termination_penalty, reward)
    return episode_ends(step_count, num_steps, alive, running, truncated)


@numba.njit(cache=True, error_model="numpy")
def features_header(desired, inputs, follower_index, pixel, cue, frames, starts, obs):  # pragma: no cover - compiled
    """The ``features`` observation's header (``FeaturesObservation.observe``) into ``obs (W, F, D)`` float32.

    The desired pixel, the last command, the cue (the followed robot's ``pixel (W, F, 2)`` where
    ``cue (W, F)``, else 0; ``pixel`` is read only there), the cue flag and the valid flow frames
    ``frames (W,)``, each cast once.
    """
    W, F = cue.shape
    for i in range(W):
        for k in range(F):
            o = obs[i, k]
            f = follower_index[k]
            o[starts[0]], o[starts[0] + 1] = desired[k, 0], desired[k, 1]
            o[starts[1]], o[starts[1] + 1] = inputs[i, f, 0], inputs[i, f, 1]
            given = cue[i, k]
            o[starts[2]] = pixel[i, k, 0] if given else 0.0
            o[starts[2] + 1] = pixel[i, k, 1] if given else 0.0
            o[starts[3]] = 1.0 if given else 0.0
            o[starts[4]] = frames[i]


@numba.njit(cache=True, error_model="numpy")
# pragma: no cover
def info_table(pixel, desired, poses, follower_index, parent, rho, alpha, inputs, time, out):
    """The numeric infos of every follower (``FormationBatch.infos``), into ``out (W F, 8)`` world-major.

    Columns: ``|pixel - desired|`` (the image error's norm, as :func:`~omniform_env.numerics.norm2`),
    the distance to the slot (``FormationWorld.world_error``: ``rho (F,)``, ``alpha (F,)`` its
    ground distance and bearing), the follower's pose (x, y, theta), its last command (v, omega)
    and the world's time.
    """
    W, F = pixel.shape[0], pixel.shape[1]
    for i in range(W):
        for k in range(F):
            r = i * F + k
            f = follower_index[k]
            out[r, 0] = _image_error(pixel, desired, i, k)
            out[r, 1] = slot_distance_at(poses, follower_index, parent, rho, alpha, i, k)
            out[r, 2], out[r, 3], out[r, 4] = poses[i, f, 0], poses[i, f, 1], poses[i, f, 2]
            out[r, 5], out[r, 6] = inputs[i, f, 0], inputs[i, f, 1]
            out[r, 7] = time[i]


@numba.njit(cache=True, error_model="numpy")
def estimates_summary(pixel, flow, own, leader_term, valid, desired, inputs, follower_index, starts,
                      out):  # pragma: no cover - compiled
    """:func:`~.layouts.summary_vector` of the pipeline's estimates (``(W F, 2)`` each, ``valid (W F,)``), into ``out``.

    ``out (W, F, 15)`` float32; ``desired (F, 2)``; the last command is each follower's input in
    ``inputs (W, N, 2)``; ``starts``: :data:`SUMMARY_STARTS`.
    """
    W, F = out.shape[0], out.shape[1]
    for i in range(W):
        for k in range(F):
            b, j = i * F + k, follower_index[k]
            _write_summary(out[i, k], starts, pixel[b, 0], pixel[b, 1], flow[b, 0], flow[b, 1], own[b, 0], own[b, 1],
                           desired[k, 0], desired[k, 1], leader_term[b, 0], leader_term[b, 1], valid[b],
                           inputs[i, j, 0], inputs[i, j, 1])
