"""Compiled kernels of the environment's step (the optional ``fast`` extra: numba).

:func:`oracle_summary` does what :class:`~.modes.OracleObservation`'s NumPy code does
(eq. 12's two terms by ``image_velocity_terms``, the annulus test, then
:func:`~.layouts.summary_vector`); :func:`applied_actions` and :func:`linear_reward` what
:meth:`~.batch.FormationBatch.step` does to the actions and for the (default) linear
reward. Each in the same floating-point operations in the same order, so observations
and rewards are the same bit for bit (``tests/test_world_kernels.py``).
"""

from __future__ import annotations

import math

import numpy as np

from ..extras import require
from .layouts import SUMMARY_FIELDS

numba = require("numba", "fast")

__all__ = ["oracle_summary", "estimates_summary", "SUMMARY_STARTS", "applied_actions", "linear_reward"]

# where each summary field starts, in the order oracle_summary writes them
SUMMARY_STARTS = np.array([SUMMARY_FIELDS[k].start for k in
                           ("pixel", "flow", "own_motion", "desired", "error", "leader_term", "valid", "last_command")],
                          dtype=np.int64)


@numba.njit(cache=True)
def oracle_summary(pixel, inputs, follower_index, d, desired, z_ground, r_min, r_max, starts, out):  # pragma: no cover
    """The oracle's summary ``out (W, F, 15)`` float32 of pixels ``(W, F, 2)``, inputs ``(W, N, 2)``, d_lf ``(W, F, 3)``.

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
            o = out[i, k]
            o[starts[0]] = x
            o[starts[0] + 1] = y
            o[starts[1]] = hu0 + gd0
            o[starts[1] + 1] = hu1 + gd1
            o[starts[2]] = u0
            o[starts[2] + 1] = u1
            o[starts[3]] = desired[k, 0]
            o[starts[3] + 1] = desired[k, 1]
            o[starts[4]] = x - desired[k, 0]
            o[starts[4] + 1] = y - desired[k, 1]
            o[starts[5]] = gd0
            o[starts[5] + 1] = gd1
            o[starts[6]] = 1.0 if (r >= r_min) and (r < r_max) else 0.0
            o[starts[7]] = u0
            o[starts[7] + 1] = u1


@numba.njit(cache=True)
def applied_actions(actions, alive, bound, out):  # pragma: no cover - compiled
    """``FormationBatch.step``'s checked actions clipped to +-``bound``, zero for ended followers, into ``out``.

    ``actions``, ``out``: ``(W, F, 2)`` float64; ``alive (W, F)``. Returns the flat index of
    the first live entry that is not finite (the caller raises), or -1.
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
    return -1


@numba.njit(cache=True)
def linear_reward(pixel, desired, actions, ended, was_alive, effort_weight, termination_penalty, out):  # pragma: no cover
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
            e0 = pixel[i, k, 0] - desired[k, 0]
            e1 = pixel[i, k, 1] - desired[k, 1]
            a0, a1 = actions[i, k, 0], actions[i, k, 1]
            penalty = termination_penalty * (1.0 if ended[i, k] else 0.0)
            out[i, k] = -math.sqrt(e0 * e0 + e1 * e1) - effort_weight * (a0 * a0 + a1 * a1) - penalty


@numba.njit(cache=True)
def estimates_summary(pixel, flow, own, leader_term, valid, desired, inputs, follower_index, starts,
                      out):  # pragma: no cover - compiled
    """:func:`~.layouts.summary_vector` of the pipeline's estimates (``(W F, 2)`` each, ``valid (W F,)``), into ``out``.

    ``out (W, F, 15)`` float32; ``desired (F, 2)``; the last command is each follower's input in
    ``inputs (W, N, 2)``; ``starts``: :data:`SUMMARY_STARTS`.
    """
    W, F = out.shape[0], out.shape[1]
    for i in range(W):
        for k in range(F):
            b = i * F + k
            o = out[i, k]
            for d in range(2):
                o[starts[0] + d] = pixel[b, d]
                o[starts[1] + d] = flow[b, d]
                o[starts[2] + d] = own[b, d]
                o[starts[3] + d] = desired[k, d]
                o[starts[4] + d] = pixel[b, d] - desired[k, d]
                o[starts[5] + d] = leader_term[b, d]
                o[starts[7] + d] = inputs[i, follower_index[k], d]
            o[starts[6]] = 1.0 if valid[b] else 0.0
