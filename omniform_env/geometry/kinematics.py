"""Unicycle kinematics (eq. 10) and relative leader-follower velocities (eqs. 9, 11).

Poses are ``(..., 3)`` arrays (X, Y, theta) in the world frame; inputs are
``(..., 2)`` arrays (v, omega). Everything broadcasts over leading axes, so one
call integrates every robot of every world.
"""

from __future__ import annotations

import numpy as np

from ..numerics import as_batch

__all__ = [
    "wrap_angle",
    "integrate_unicycle",
    "relative_position",
    "relative_pose",
    "relative_velocity",
    "leader_input",
]


def wrap_angle(theta) -> np.ndarray:
    """Angle wrapped to [-pi, pi)."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi


def integrate_unicycle(poses, inputs, dt: float, substeps: int = 1) -> np.ndarray:
    """Integrate eq. (10) exactly over ``dt`` with the inputs held constant.

    ``poses``: ``(..., 3)``; ``inputs``: ``(..., 2)`` = (v, omega). Each of the
    ``substeps`` is an exact circular arc (a straight segment when omega = 0), so
    the result does not depend on ``substeps`` except through round-off; callers
    whose inputs change within ``dt`` (a leader schedule) pass one substep at a time.

    >>> integrate_unicycle([0.0, 0.0, 0.0], [1.0, np.pi / 2], 1.0).round(6).tolist()
    [0.63662, 0.63662, 1.570796]
    """
    p = as_batch(poses, 3, "poses").copy()
    u = as_batch(inputs, 2, "inputs")
    v, w = u[..., 0], u[..., 1]
    h = float(dt) / int(substeps)
    wh = w * h
    small = np.abs(wh) < 1e-9
    # sin(wh)/w and (1 - cos(wh))/w, with their series where w ~ 0
    safe_w = np.where(small, 1.0, w)
    s = np.where(small, h * (1.0 - wh * wh / 6.0), np.sin(wh) / safe_w)
    c = np.where(small, h * wh / 2.0, (1.0 - np.cos(wh)) / safe_w)
    for _ in range(int(substeps)):
        th = p[..., 2]
        cos_t, sin_t = np.cos(th), np.sin(th)
        p[..., 0] += v * (s * cos_t - c * sin_t)
        p[..., 1] += v * (s * sin_t + c * cos_t)
        p[..., 2] = wrap_angle(th + wh)
    return p


def relative_position(observer, target) -> np.ndarray:
    """Target position in the observer's frame, R_f^T (T_l - T_f) of eq. (5): ``(..., 2)``.

    ``observer``: poses ``(..., 3)``; ``target``: poses ``(..., 3)`` or points ``(..., 2)``.
    """
    o = as_batch(observer, 3, "observer")
    t = as_batch(target, (2, 3), "target")
    dx = t[..., 0] - o[..., 0]
    dy = t[..., 1] - o[..., 1]
    c, s = np.cos(o[..., 2]), np.sin(o[..., 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def relative_pose(observer, target) -> np.ndarray:
    """Target pose (x, y, theta_l - theta_f) in the observer's frame: ``(..., 3)``."""
    o = as_batch(observer, 3, "observer")
    t = as_batch(target, 3, "target")
    xy = relative_position(o, t)
    return np.concatenate([xy, wrap_angle(t[..., 2] - o[..., 2])[..., None]], axis=-1)


def leader_input(follower, leader, leader_inputs, relative=None) -> np.ndarray:
    """External input d_lf = (F_lf, omega_l) of eq. (12), F_lf as defined below eq. (11).

    ``follower``, ``leader``: poses ``(..., 3)``; ``leader_inputs``: ``(..., 2)``;
    ``relative``: the leader's :func:`relative_position` to the follower if the
    caller has it already (it is not recomputed). Returns ``(..., 3)``.
    """
    f = as_batch(follower, 3, "follower")
    l_ = as_batch(leader, 3, "leader")
    ul = as_batch(leader_inputs, 2, "leader_inputs")
    v_l, w_l = ul[..., 0], ul[..., 1]
    dth = l_[..., 2] - f[..., 2]
    # R_f^T (-(Y_l - Y_f), X_l - X_f) = e3 x (R_f^T (T_l - T_f))
    rel = relative_position(f, l_) if relative is None else relative
    out = np.empty(np.broadcast_shapes(dth.shape, rel.shape[:-1], w_l.shape) + (3,))
    np.add(np.cos(dth) * v_l, rel[..., 1] * w_l, out=out[..., 0])
    np.subtract(np.sin(dth) * v_l, rel[..., 0] * w_l, out=out[..., 1])
    out[..., 2] = w_l
    return out


def relative_velocity(follower, leader, follower_inputs, leader_inputs) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (11): (Omega_lf, V_lf), velocity of a leader point relative to the follower's camera.

    A point q_lf of the leader, written in the follower frame, moves as
    q_lf' = Omega_lf x q_lf + V_lf (eq. 9). Returns ``(..., 3)`` and ``(..., 3)``.
    """
    uf = as_batch(follower_inputs, 2, "follower_inputs")
    d = leader_input(follower, leader, leader_inputs)
    zeros = np.zeros(d.shape[:-1])
    omega = np.stack([zeros, zeros, d[..., 2] - uf[..., 1]], axis=-1)
    v = np.stack([d[..., 0] - uf[..., 0], d[..., 1], zeros], axis=-1)
    return omega, v
