"""Unicycle integration (eq. 10) and relative velocities (eqs. 9, 11) against independent derivations."""

import numpy as np
import pytest

from omniform_env.geometry.camera import interaction_matrices, project
from omniform_env.geometry.kinematics import (
    integrate_unicycle,
    leader_input,
    relative_pose,
    relative_position,
    relative_velocity,
    wrap_angle,
)

BATCHES = [(), (1,), (2, 3)]


def rk4_unicycle(pose, u, dt, n=2000):
    def f(p):
        return np.stack([u[..., 0] * np.cos(p[..., 2]), u[..., 0] * np.sin(p[..., 2]), u[..., 1]], -1)

    p = np.array(pose, dtype=float)
    h = dt / n
    for _ in range(n):
        k1 = f(p)
        k2 = f(p + h / 2 * k1)
        k3 = f(p + h / 2 * k2)
        k4 = f(p + h * k3)
        p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return p


@pytest.mark.parametrize("shape", BATCHES)
def test_exact_arc_matches_rk4(shape):
    rng = np.random.default_rng(0)
    pose = rng.normal(size=shape + (3,))
    u = rng.normal(size=shape + (2,))
    u[..., 1] = np.where(np.abs(u[..., 1]) < 0.1, 0.0, u[..., 1])  # include straight lines
    got = integrate_unicycle(pose, u, 1.3)
    ref = rk4_unicycle(pose, u, 1.3)
    assert got.shape == shape + (3,)
    assert np.allclose(got[..., :2], ref[..., :2], atol=1e-9)
    assert np.allclose(wrap_angle(got[..., 2] - ref[..., 2]), 0.0, atol=1e-9)


def test_known_motions():
    assert np.allclose(integrate_unicycle([1.0, 2.0, 0.0], [0.5, 0.0], 4.0), [3.0, 2.0, 0.0])
    # a full circle returns to the start
    circle = integrate_unicycle([0.3, -0.2, 0.4], [1.0, 0.5], 2 * np.pi / 0.5)
    assert np.allclose(circle[:2], [0.3, -0.2], atol=1e-12)
    # tiny omega is continuous with omega = 0
    a = integrate_unicycle([0.0, 0.0, 0.3], [1.0, 1e-12], 2.0)
    b = integrate_unicycle([0.0, 0.0, 0.3], [1.0, 0.0], 2.0)
    assert np.allclose(a, b, atol=1e-10)


def test_substeps_do_not_change_exact_arcs():
    pose, u = np.array([0.1, 0.2, 0.3]), np.array([0.8, -0.6])
    assert np.allclose(integrate_unicycle(pose, u, 0.5, substeps=1), integrate_unicycle(pose, u, 0.5, substeps=7))


def test_relative_pose_known_value():
    f = np.array([1.0, 1.0, np.pi / 2])  # facing +Y
    l_ = np.array([1.0, 3.0, np.pi])
    assert np.allclose(relative_position(f, l_), [2.0, 0.0])
    assert np.allclose(relative_pose(f, l_), [2.0, 0.0, np.pi / 2])


@pytest.mark.parametrize("shape", BATCHES)
def test_eq11_matches_finite_differences(shape):
    """q_lf' = Omega_lf x q_lf + V_lf (eqs. 9, 11) for a point anywhere on the leader's body."""
    rng = np.random.default_rng(1)
    f = rng.normal(size=shape + (3,)) * 3
    l_ = rng.normal(size=shape + (3,)) * 3
    uf = rng.normal(size=shape + (2,))
    ul = rng.normal(size=shape + (2,))
    body = rng.normal(size=shape + (2,)) * 0.3  # point in the leader's own frame

    def point_in_follower(h):
        fh, lh = integrate_unicycle(f, uf, h), integrate_unicycle(l_, ul, h)
        c, s = np.cos(lh[..., 2]), np.sin(lh[..., 2])
        world = lh[..., :2] + np.stack([c * body[..., 0] - s * body[..., 1], s * body[..., 0] + c * body[..., 1]], -1)
        return relative_position(fh, np.concatenate([world, np.zeros(shape + (1,))], -1))

    h = 1e-5
    fd = (point_in_follower(h) - point_in_follower(-h)) / (2 * h)
    omega, v = relative_velocity(f, l_, uf, ul)
    q = np.concatenate([point_in_follower(0.0), np.zeros(shape + (1,))], -1)
    predicted = np.cross(omega, q) + v
    assert np.allclose(predicted[..., :2], fd, atol=1e-7)
    assert np.allclose(predicted[..., 2], 0.0)


def test_pixel_flow_of_followed_robot_matches_finite_differences():
    """Eq. (12) H u_f + G d_lf is the time derivative of the followed robot's pixel."""
    rng = np.random.default_rng(2)
    f = np.array([0.0, 0.0, 0.2])
    l_ = np.array([2.0, 1.0, -0.3])
    uf, ul = rng.normal(size=2), rng.normal(size=2)
    zg = -1.0

    def pixel(h):
        xy = relative_position(integrate_unicycle(f, uf, h), integrate_unicycle(l_, ul, h))
        return project(np.append(xy, zg))

    h = 1e-5
    fd = (pixel(h) - pixel(-h)) / (2 * h)
    H, G = interaction_matrices(pixel(0.0), zg)
    assert np.allclose(H @ uf + G @ leader_input(f, l_, ul), fd, atol=1e-8)
