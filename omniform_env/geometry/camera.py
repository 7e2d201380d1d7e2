"""Paracatadioptric camera geometry: projection, optical flow and interaction matrices.

Pure functions on batched NumPy arrays: points are ``(..., 3)`` in the camera
(= follower) frame (X forward, Y left, Z up, mirror focus at the origin), image
points are ``(..., 2)`` normalised image coordinates of eq. (1) of the paper
(the horizon Z = 0 is the unit circle; the ground maps inside it). Lengths are
in units of mirror height when ``z_ground = -1``.
"""

from __future__ import annotations

import numpy as np

from ..numerics import as_batch

__all__ = [
    "project",
    "projection_depth",
    "back_project_to_ground",
    "ground_depth",
    "flow",
    "planar_flow",
    "interaction_matrices",
    "image_velocity_terms",
    "interaction_determinant",
    "desired_pixel",
    "image_radius_to_ground_distance",
    "ground_distance_to_image_radius",
]


def _image_z(pixels: np.ndarray) -> np.ndarray:
    """z = (x^2 + y^2 - 1) / 2, the paper's shorthand below eq. (2)."""
    return 0.5 * (pixels[..., 0] ** 2 + pixels[..., 1] ** 2 - 1.0)


def projection_depth(points) -> np.ndarray:
    """lambda = -Z + |q| of eq. (1), shape ``points.shape[:-1]``; zero on the positive Z axis.

    >>> float(projection_depth([0.0, 0.0, -1.0]))
    2.0
    """
    q = as_batch(points, 3, "points")
    return -q[..., 2] + np.linalg.norm(q, axis=-1)


def project(points) -> np.ndarray:
    """Eq. (1): paracatadioptric projection (x, y) = (X, Y) / lambda.

    ``points``: ``(..., 3)`` in the camera frame. Returns ``(..., 2)``.
    Precondition: the point is not on the positive Z axis (lambda > 0).

    >>> project([1.0, 0.0, -1.0]).round(6).tolist()   # 45 degrees below the horizon
    [0.414214, 0.0]
    """
    q = as_batch(points, 3, "points")
    lam = projection_depth(q)
    return q[..., :2] / lam[..., None]


def ground_depth(pixels, z_ground) -> np.ndarray:
    """lambda = Z_ground / z for an image point of the ground plane (docs/paper.md: z = Z / lambda).

    ``pixels``: ``(..., 2)`` strictly inside the unit disk; ``z_ground < 0``.
    """
    p = as_batch(pixels, 2, "pixels")
    return np.asarray(z_ground, dtype=np.float64) / _image_z(p)


def back_project_to_ground(pixels, z_ground) -> np.ndarray:
    """Inverse of eq. (1) for ground points: the point (lambda x, lambda y, Z_ground).

    ``pixels``: ``(..., 2)`` strictly inside the unit disk (below the horizon);
    ``z_ground``: scalar or broadcastable, negative. Returns ``(..., 3)``.

    >>> back_project_to_ground([0.41421356, 0.0], -1.0).round(6).tolist()
    [1.0, 0.0, -1.0]
    """
    p = as_batch(pixels, 2, "pixels")
    lam = ground_depth(p, z_ground)
    zg = np.broadcast_to(np.asarray(z_ground, dtype=np.float64), lam.shape)
    return np.concatenate([p * lam[..., None], zg[..., None]], axis=-1)


def flow(pixels, lam, omega, v) -> np.ndarray:
    """Eq. (2), general form: image velocity of a point moving as q' = Omega x q + V.

    ``pixels``: ``(..., 2)``; ``lam``: ``(...)`` the depth lambda of eq. (1);
    ``omega``, ``v``: ``(..., 3)`` angular and linear velocity of the point
    relative to the camera (docs/paper.md, frames). Returns ``(..., 2)``.
    """
    p = as_batch(pixels, 2, "pixels")
    om = as_batch(omega, 3, "omega")
    vel = as_batch(v, 3, "v")
    x, y = p[..., 0], p[..., 1]
    z = _image_z(p)
    inv = 1.0 / (np.asarray(lam, dtype=np.float64) * (1.0 + z))
    xd = (x * y * om[..., 0] + (z - x * x) * om[..., 1] - y * om[..., 2]
          + inv * ((1 + z - x * x) * vel[..., 0] - x * y * vel[..., 1] + x * vel[..., 2]))
    yd = ((y * y - z) * om[..., 0] - x * y * om[..., 1] + x * om[..., 2]
          + inv * (-x * y * vel[..., 0] + (1 + z - y * y) * vel[..., 1] + y * vel[..., 2]))
    return np.stack([xd, yd], axis=-1)


def planar_flow(pixels, lam, omega_z, v_xy) -> np.ndarray:
    """Eq. (2), planar motion: Omega = (0, 0, omega_z), V = (V_x, V_y, 0).

    ``pixels``: ``(..., 2)``; ``lam``, ``omega_z``: ``(...)``; ``v_xy``: ``(..., 2)``.
    Returns ``(..., 2)``.

    >>> planar_flow([0.5, 0.0], 1.0, 1.0, [0.0, 0.0]).tolist()   # pure rotation
    [0.0, 0.5]
    """
    vxy = as_batch(v_xy, 2, "v_xy")
    wz = np.asarray(omega_z, dtype=np.float64)
    zeros = np.zeros(np.broadcast_shapes(wz.shape, vxy.shape[:-1]))
    omega = np.stack([zeros, zeros, zeros + wz], axis=-1)
    v = np.concatenate([vxy, zeros[..., None]], axis=-1)
    return flow(pixels, lam, omega, v)


def interaction_matrices(pixels, z_ground) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (12): p' = H(p) u_f + G(p) d_lf under the ground-plane constraint.

    ``pixels``: ``(..., 2)`` inside the unit disk; ``z_ground < 0``.
    Returns ``H`` of shape ``(..., 2, 2)`` (input u_f = (v_f, omega_f)) and ``G``
    of shape ``(..., 2, 3)`` (external input d_lf = (F_lf, omega_l)), with
    1/lambda = z / Z_ground.

    >>> H, G = interaction_matrices([0.5, 0.0], -1.0)
    >>> H.round(4).tolist()
    [[-0.225, 0.0], [0.0, -0.5]]
    """
    p = as_batch(pixels, 2, "pixels")
    x, y = p[..., 0], p[..., 1]
    a, b, c = _interaction_coefficients(p, z_ground)
    H = np.stack([np.stack([-a, y], -1), np.stack([-b, -x], -1)], -2)
    G = np.stack([np.stack([a, b, -y], -1), np.stack([b, c, x], -1)], -2)
    return H, G


def _interaction_coefficients(p, z_ground):
    """The entries a, b, c of eq. (12)'s H and G of pixels ``p (..., 2)`` (the one place their formula is written)."""
    x, y = p[..., 0], p[..., 1]
    z = _image_z(p)
    s = z / (np.asarray(z_ground, dtype=np.float64) * (1.0 + z))  # 1 / ((1 + z) lambda)
    return s * (1.0 + z - x * x), -s * x * y, s * (1.0 + z - y * y)


def image_velocity_terms(pixels, z_ground, u_f, d_lf) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (12)'s two terms, ``H(p) u_f`` and ``G(p) d_lf``, without forming H and G.

    ``pixels``: ``(..., 2)``; ``u_f``: ``(..., 2)`` = (v_f, omega_f); ``d_lf``:
    ``(..., 3)`` = (F_lf, omega_l). Returns two ``(..., 2)`` arrays whose sum is
    the image velocity p'. Written out per component: on a large batch this is
    several times faster than the matrix products with :func:`interaction_matrices`.

    >>> Hu, Gd = image_velocity_terms([0.5, 0.0], -1.0, [1.0, 0.0], [0.0, 0.0, 1.0])
    >>> Hu.round(4).tolist(), Gd.round(4).tolist()
    ([-0.225, 0.0], [0.0, 0.5])
    """
    p = as_batch(pixels, 2, "pixels")
    u = as_batch(u_f, 2, "u_f")
    d = as_batch(d_lf, 3, "d_lf")
    x, y = p[..., 0], p[..., 1]
    a, b, c = _interaction_coefficients(p, z_ground)
    shape = np.broadcast_shapes(x.shape, u.shape[:-1], d.shape[:-1]) + (2,)
    Hu, Gd = np.empty(shape), np.empty(shape)
    np.add(-a * u[..., 0], y * u[..., 1], out=Hu[..., 0])
    np.subtract(-b * u[..., 0], x * u[..., 1], out=Hu[..., 1])
    np.subtract(a * d[..., 0] + b * d[..., 1], y * d[..., 2], out=Gd[..., 0])
    np.add(b * d[..., 0] + c * d[..., 1], x * d[..., 2], out=Gd[..., 1])
    return Hu, Gd


def interaction_determinant(pixels, z_ground) -> np.ndarray:
    """det H = -x z^2 / ((1 + z) Z_ground) (docs/paper.md): zero at x = 0 and on the horizon.

    >>> float(interaction_determinant([0.5, 0.0], -1.0))
    0.1125
    """
    p = as_batch(pixels, 2, "pixels")
    z = _image_z(p)
    return -p[..., 0] * z * z / ((1.0 + z) * np.asarray(z_ground, dtype=np.float64))


def desired_pixel(r_d, alpha_d) -> np.ndarray:
    """(x_d, y_d) = (r_d cos alpha_d, r_d sin alpha_d), section 3.4. Returns ``(..., 2)``."""
    r = np.asarray(r_d, dtype=np.float64)
    a = np.asarray(alpha_d, dtype=np.float64)
    return np.stack(np.broadcast_arrays(r * np.cos(a), r * np.sin(a)), axis=-1)


def image_radius_to_ground_distance(r, z_ground) -> np.ndarray:
    """rho = |Z_ground| 2 r / (1 - r^2) for a ground point at image radius r < 1 (docs/paper.md).

    >>> round(float(image_radius_to_ground_distance(2 ** -0.5, -1.0)), 6)   # 2 sqrt(2)
    2.828427
    """
    r = np.asarray(r, dtype=np.float64)
    return np.abs(np.asarray(z_ground, dtype=np.float64)) * 2.0 * r / (1.0 - r * r)


def ground_distance_to_image_radius(rho, z_ground) -> np.ndarray:
    """r = rho / (h + sqrt(rho^2 + h^2)), h = |Z_ground|: inverse of the above (r = tan(phi / 2))."""
    rho = np.asarray(rho, dtype=np.float64)
    h = np.abs(np.asarray(z_ground, dtype=np.float64))
    return rho / (h + np.sqrt(rho * rho + h * h))
