"""Camera geometry: known values, batch shapes, round trips, degenerate inputs, independent cross-checks."""

import numpy as np
import pytest

from omniform_env.geometry.camera import (
    back_project_to_ground,
    desired_pixel,
    flow,
    ground_distance_to_image_radius,
    image_radius_to_ground_distance,
    image_velocity_terms,
    interaction_determinant,
    interaction_matrices,
    planar_flow,
    project,
    projection_depth,
)

BATCHES = [(), (1,), (2, 3)]


def unified_model(points, xi=1.0):
    """Independent route (docs/paper.md, frames): unified central catadioptric model of (X, Y, -Z), identity
    intrinsics."""
    q = np.asarray(points, dtype=float) * np.array([1.0, 1.0, -1.0])
    s = q / np.linalg.norm(q, axis=-1, keepdims=True)  # onto the unit sphere
    return s[..., :2] / (s[..., 2:3] + xi)


def random_ground_points(rng, shape, z_ground=-1.0, rho_max=8.0):
    rho = rng.uniform(0.2, rho_max, shape)
    phi = rng.uniform(-np.pi, np.pi, shape)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), np.full(shape, z_ground)], -1)


def test_project_known_values():
    # straight down is the image centre; the horizon maps to the unit circle
    assert np.allclose(project([0.0, 0.0, -1.0]), [0.0, 0.0])
    assert np.allclose(project([3.0, 0.0, 0.0]), [1.0, 0.0])
    assert np.allclose(project([0.0, -2.0, 0.0]), [0.0, -1.0])
    # 45 degrees below the horizon: r = tan(22.5 deg)
    assert np.allclose(np.linalg.norm(project([1.0, 1.0, -np.sqrt(2)])), np.tan(np.pi / 8))


@pytest.mark.parametrize("shape", BATCHES)
def test_project_matches_unified_model(shape):
    rng = np.random.default_rng(0)
    q = rng.normal(size=shape + (3,))
    q[..., 2] = -np.abs(q[..., 2]) - 0.1
    assert project(q).shape == shape + (2,)
    assert np.allclose(project(q), unified_model(q), atol=1e-12)


def test_z_equals_Z_over_lambda():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(50, 3))
    p = project(q)
    z = 0.5 * (np.sum(p**2, -1) - 1)
    assert np.allclose(z, q[:, 2] / projection_depth(q), atol=1e-12)


@pytest.mark.parametrize("shape", BATCHES)
def test_back_project_round_trip(shape):
    rng = np.random.default_rng(2)
    zg = -1.3
    q = random_ground_points(rng, shape, zg)
    p = project(q)
    assert back_project_to_ground(p, zg).shape == shape + (3,)
    assert np.allclose(back_project_to_ground(p, zg), q, atol=1e-9)
    # and the other way: pixels of the ground disk
    r = rng.uniform(0.0, 0.95, shape)
    a = rng.uniform(-np.pi, np.pi, shape)
    pix = np.stack([r * np.cos(a), r * np.sin(a)], -1)
    assert np.allclose(project(back_project_to_ground(pix, zg)), pix, atol=1e-12)


def test_back_project_degenerate_horizon():
    with np.errstate(divide="ignore", invalid="ignore"):
        q = back_project_to_ground([1.0, 0.0], -1.0)
    assert not np.all(np.isfinite(q))  # the horizon has no ground point


def test_shape_errors_name_argument():
    with pytest.raises(ValueError, match="points"):
        project([1.0, 2.0])
    with pytest.raises(ValueError, match="pixels"):
        interaction_matrices([[1.0, 2.0, 3.0]], -1.0)
    with pytest.raises(ValueError, match="v_xy"):
        planar_flow([0.1, 0.2], 1.0, 0.0, [1.0])


def finite_difference_flow(q, omega, v, h=1e-5):
    """Central differences of eq. (1) along q' = Omega x q + V."""
    qdot = np.cross(omega, q) + v
    return (project(q + h * qdot) - project(q - h * qdot)) / (2 * h)


@pytest.mark.parametrize("shape", BATCHES)
def test_general_flow_matches_finite_differences(shape):
    rng = np.random.default_rng(3)
    q = rng.normal(size=shape + (3,))
    q[..., 2] = -np.abs(q[..., 2]) - 0.3
    omega = rng.normal(size=shape + (3,))
    v = rng.normal(size=shape + (3,))
    got = flow(project(q), projection_depth(q), omega, v)
    assert got.shape == shape + (2,)
    assert np.allclose(got, finite_difference_flow(q, omega, v), atol=1e-8)


@pytest.mark.parametrize("shape", BATCHES)
def test_planar_flow_matches_finite_differences(shape):
    rng = np.random.default_rng(4)
    q = random_ground_points(rng, shape)
    wz = rng.normal(size=shape)
    vxy = rng.normal(size=shape + (2,))
    omega = np.stack([np.zeros(shape), np.zeros(shape), wz], -1)
    v = np.concatenate([vxy, np.zeros(shape + (1,))], -1)
    got = planar_flow(project(q), projection_depth(q), wz, vxy)
    assert got.shape == shape + (2,)
    assert np.allclose(got, finite_difference_flow(q, omega, v), atol=1e-8)


@pytest.mark.parametrize("shape", BATCHES)
def test_interaction_matrices_match_eq2(shape):
    """Eq. (12) = eq. (2) with eq. (11)'s Omega_lf, V_lf, for random u_f and d_lf."""
    rng = np.random.default_rng(5)
    zg = -0.8
    q = random_ground_points(rng, shape, zg)
    p = project(q)
    u = rng.normal(size=shape + (2,))
    d = rng.normal(size=shape + (3,))
    H, G = interaction_matrices(p, zg)
    assert H.shape == shape + (2, 2) and G.shape == shape + (2, 3)
    got = (H @ u[..., None] + G @ d[..., None])[..., 0]
    omega_z = d[..., 2] - u[..., 1]
    vxy = np.stack([d[..., 0] - u[..., 0], d[..., 1]], -1)
    assert np.allclose(got, planar_flow(p, projection_depth(q), omega_z, vxy), atol=1e-12)


def test_static_point_flow_is_H_u():
    """A follower driving at (v_f, omega_f) sees static ground points move as H u_f (docs/paper.md)."""
    rng = np.random.default_rng(6)
    q = random_ground_points(rng, (20,))
    v_f, w_f = 0.7, -0.3
    omega = np.tile([0.0, 0.0, -w_f], (20, 1))
    v = np.tile([-v_f, 0.0, 0.0], (20, 1))
    H, _ = interaction_matrices(project(q), -1.0)
    assert np.allclose(H @ np.array([v_f, w_f]), finite_difference_flow(q, omega, v), atol=1e-8)


@pytest.mark.parametrize("shape", BATCHES)
def test_det_H_closed_form(shape):
    rng = np.random.default_rng(7)
    zg = -1.7
    r = rng.uniform(0.01, 0.99, shape)
    a = rng.uniform(-np.pi, np.pi, shape)
    p = np.stack([r * np.cos(a), r * np.sin(a)], -1)
    H, _ = interaction_matrices(p, zg)
    x, z = p[..., 0], 0.5 * (r**2 - 1)
    closed = -x * z**2 / ((1 + z) * zg)
    assert np.allclose(np.linalg.det(H), closed, atol=1e-12)
    assert np.allclose(interaction_determinant(p, zg), closed, atol=1e-12)


def test_det_H_singular_sets():
    assert interaction_determinant([0.0, 0.5], -1.0) == 0.0  # x = 0
    assert abs(interaction_determinant([1.0, 0.0], -1.0)) < 1e-15  # horizon


def test_desired_pixel_and_radius_conversion():
    assert np.allclose(desired_pixel(0.5, 0.0), [0.5, 0.0])
    assert desired_pixel([0.5, 0.7], [0.1, 0.2]).shape == (2, 2)
    rho = image_radius_to_ground_distance(2**-0.5, -1.0)
    assert np.isclose(rho, 2 * np.sqrt(2))  # docs/paper.md
    # independent route: project the ground point at that distance
    assert np.isclose(np.linalg.norm(project([rho, 0.0, -1.0])), 2**-0.5)
    r = np.linspace(0.01, 0.95, 20)
    assert np.allclose(ground_distance_to_image_radius(image_radius_to_ground_distance(r, -2.0), -2.0), r)



def test_image_velocity_terms_equal_the_matrix_products_of_eq_12():
    rng = np.random.default_rng(3)
    p = rng.uniform(-0.6, 0.6, (4, 5, 2))
    u = rng.normal(size=(4, 5, 2))
    d = rng.normal(size=(4, 5, 3))
    H, G = interaction_matrices(p, -1.3)
    Hu, Gd = image_velocity_terms(p, -1.3, u, d)
    np.testing.assert_allclose(Hu, (H @ u[..., None])[..., 0], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(Gd, (G @ d[..., None])[..., 0], rtol=1e-13, atol=1e-15)
