"""The paracatadioptric image renderer (omniform_env/vision/render.py)."""

import numpy as np
import pytest

from omniform_env.geometry.camera import project
from omniform_env.sim.scenario import load_scenario
from omniform_env.vision.render import (
    BODY_GREY,
    FOOTPRINT_DARK,
    FOOTPRINT_LIGHT,
    TEXELS,
    TEXTURE_PERIOD,
    CameraRays,
    ImageRenderer,
    floor_texture,
    image_to_pixel,
    pixel_grid,
    pixel_to_image,
)

SC = load_scenario("v_formation")
FAR = 1e4   # a robot this far away is not in any image


def renderer(size=64, body_height=1.0):
    return ImageRenderer(SC, [1, 2], size, body_height=body_height)


def poses(camera=(0.0, 0.0, 0.0), others=((FAR, FAR, 0.0), (-FAR, FAR, 0.0))):
    """One world: robot 0 and the other follower where ``others`` says, follower 1 (robot 1) at ``camera``."""
    p = np.array([others[0], camera, others[1]], dtype=np.float64)
    return p[None]


def test_pixel_grid_and_conversions_round_trip():
    g = pixel_grid(8)
    assert g.shape == (8, 8, 2)
    np.testing.assert_allclose(g[0, 0], [-1 + 1 / 8, 1 - 1 / 8])
    uv = image_to_pixel(g, 8)
    np.testing.assert_allclose(uv[3, 5], [5.0, 3.0], atol=1e-12)       # (u, v) = (column, row)
    np.testing.assert_allclose(pixel_to_image(uv, 8), g, atol=1e-12)


def test_pixel_ray_hits_the_ground_where_eq1_says():
    rays = CameraRays(64, SC.z_ground, SC.r_min)
    p = pixel_grid(64).reshape(-1, 2)[rays.floor]
    g = rays.ground[:, rays.floor].T.astype(np.float64)
    near = rays.rho[rays.floor] < 60.0                                   # not clamped near the horizon
    q = np.concatenate([g, np.full((len(g), 1), SC.z_ground)], -1)
    np.testing.assert_allclose(project(q[near]), p[near], atol=2e-6)    # project(back-project(p)) = p
    r = np.sqrt((p ** 2).sum(-1))
    assert r.min() >= SC.r_min and r.max() < 1.0
    # a known pixel: image radius 1/sqrt(2) is ground distance 2 sqrt(2)
    rho = np.sqrt((g ** 2).sum(-1))
    k = np.argmin(np.abs(r - 2 ** -0.5))
    assert abs(rho[k] - 2 * r[k] / (1 - r[k] ** 2)) < 1e-5


def test_floor_pixels_sample_the_texture_at_their_ground_point():
    rend = renderer(64)
    cam = (3.3, -1.7, 0.6)
    img = rend.render(poses(cam))[0, 0].reshape(-1)
    rays, tex = rend.rays, floor_texture(0)
    c, s = np.cos(cam[2]), np.sin(cam[2])
    gx, gy = rays.ground.astype(np.float64)
    X, Y = cam[0] + c * gx - s * gy, cam[1] + s * gx + c * gy
    scale = TEXELS / TEXTURE_PERIOD
    iu = np.floor(X * scale).astype(np.int64) % TEXELS
    iv = np.floor(Y * scale).astype(np.int64) % TEXELS
    expected = tex[rays.level, iu, iv]
    f = rays.floor
    assert np.mean(img[f] == expected[f]) > 0.995                       # texel boundaries: float32 rounding
    assert img[f & (rays.radius < 0.8)].std() > 10                       # structure for the flow


def test_blind_disk_and_beyond_horizon_are_dark():
    rend = renderer(64)
    img = rend.render(poses((1.0, 2.0, 0.3)))[0, 0]
    r = np.sqrt((pixel_grid(64) ** 2).sum(-1))
    assert np.all(img[r < SC.r_min] == 0) and np.all(img[r >= 1.0] == 0)
    assert np.all(img[(r > SC.r_min + 0.05) & (r < 0.95)] > 0)          # the floor texture is never 0


def _ray_march_hits(rays, centre, R, body_height, z_ground):
    """Independent check: march each pixel's 3D ray from the mirror to the floor; which pixels a body or footprint
    stops."""
    s = np.linspace(0.0, 1.0, 2001)[:, None]                            # fraction of the way to the ground point
    gx, gy = rays.ground.astype(np.float64)
    ux, uy = rays.direction.astype(np.float64)
    # only rays that pass within 1.5 R of the centre can meet the robot: march those
    near = np.flatnonzero(np.abs(ux * centre[1] - uy * centre[0]) < 1.5 * R)
    footprint_all, body_all = np.zeros(gx.size, bool), np.zeros(gx.size, bool)
    gx, gy = gx[near], gy[near]
    x, y = s * gx, s * gy
    height = abs(z_ground) * (1.0 - s)                                    # above the floor
    inside = (x - centre[0]) ** 2 + (y - centre[1]) ** 2 < R * R
    footprint = inside[-1]
    body = np.any(inside & (height < body_height), axis=0) & ~footprint
    footprint_all[near], body_all[near] = footprint, body
    return footprint_all & rays.floor, body_all & rays.floor


@pytest.mark.parametrize("body_height", [1.0, 0.4])
def test_an_occluding_robot_covers_the_expected_pixels(body_height):
    rend = renderer(128, body_height)
    centre = (1.2, 0.5)
    img = rend.render(poses((0.0, 0.0, 0.0), others=((centre[0], centre[1], 0.4), (FAR, FAR, 0.0))))[0, 0]
    flat = img.reshape(-1)
    floor_only = rend.render(poses((0.0, 0.0, 0.0)))[0, 0].reshape(-1)
    footprint, body = _ray_march_hits(rend.rays, centre, SC.robot_radius, body_height, SC.z_ground)
    assert footprint.sum() >= 8 and body.sum() >= 8
    clear = ~np.isin(floor_only, [FOOTPRINT_LIGHT, FOOTPRINT_DARK, BODY_GREY])  # floor texels that cannot be mistaken
    drawn_fp = np.isin(flat, [FOOTPRINT_LIGHT, FOOTPRINT_DARK]) & clear
    drawn_body = (flat == BODY_GREY) & clear
    # the march samples the ray finitely: allow a pixel or two on the silhouette
    assert np.sum(drawn_fp != (footprint & clear)) <= 2
    assert np.sum(drawn_body != (body & clear)) <= 2
    assert np.all(flat[~footprint & ~body] == floor_only[~footprint & ~body])
    # a short body lets the far floor show: fewer body pixels than the full-height one
    if body_height < 1.0:
        _, tall = _ray_march_hits(rend.rays, centre, SC.robot_radius, 1.0, SC.z_ground)
        assert body.sum() < tall.sum()


def test_the_footprint_pattern_moves_with_the_robot():
    rend = renderer(128)
    a = rend.render(poses(others=((2.0, 0.0, 0.0), (FAR, FAR, 0.0))))[0, 0]
    b = rend.render(poses(others=((2.0, 0.0, np.pi / 4), (FAR, FAR, 0.0))))[0, 0]
    fp = np.isin(a, [FOOTPRINT_LIGHT, FOOTPRINT_DARK])
    assert fp.sum() > 10
    # an eighth of a turn swaps the light and dark sectors of the target
    assert np.mean((a[fp] == FOOTPRINT_LIGHT) != (b[fp] == FOOTPRINT_LIGHT)) > 0.8


def test_shapes_and_batch_agree_with_single_worlds():
    rend = renderer(32)
    rng = np.random.default_rng(0)
    p = np.concatenate([rng.uniform(-3, 3, (4, 3, 2)), rng.uniform(-np.pi, np.pi, (4, 3, 1))], -1)
    imgs = rend.render(p)
    assert imgs.shape == (4, 2, 32, 32) and imgs.dtype == np.uint8
    for i in range(4):
        np.testing.assert_array_equal(rend.render(p[i:i + 1])[0], imgs[i])
    out = np.zeros_like(imgs)
    assert rend.render(p, out=out) is out
    with pytest.raises(ValueError, match="poses"):
        rend.render(p[..., :2])
    with pytest.raises(ValueError, match="out"):
        rend.render(p, out=np.zeros((4, 2, 31, 32), np.uint8))


def test_rigid_motion_of_the_camera_moves_the_image():
    rend = renderer(64)
    a = rend.render(poses((0.7, 0.2, 0.3)))[0, 0]
    # a quarter turn of the camera in place: the image turns by a quarter the other way (exactly, on this grid)
    b = rend.render(poses((0.7, 0.2, 0.3 + np.pi / 2)))[0, 0]
    assert np.mean(np.rot90(b, k=1) == a) > 0.995
    inner = rend.rays.floor.reshape(64, 64) & (rend.rays.radius.reshape(64, 64) < 0.8)
    assert np.mean(b[inner] == a[inner]) < 0.2
    # a translation by one period of the floor: the same image
    c = rend.render(poses((0.7 + TEXTURE_PERIOD, 0.2 - TEXTURE_PERIOD, 0.3)))[0, 0]
    assert np.mean(c == a) > 0.995
    # a small forward step: the floor flows outward in front (the image differs)
    d = rend.render(poses((0.8, 0.2, 0.3)))[0, 0]
    assert np.mean(d[inner] != a[inner]) > 0.3


def test_texture_footprint_is_the_targets_pixels_and_moves_with_the_robot():
    target = ImageRenderer(SC, [1, 2], 256)
    texture = ImageRenderer(SC, [1, 2], 256, footprint="texture")
    robot = (1.6, 0.4, 0.4)
    a = texture.render(poses(others=(robot, (FAR, FAR, 0.0))))[0, 0]
    t = target.render(poses(others=(robot, (FAR, FAR, 0.0))))[0, 0]
    floor = texture.render(poses())[0, 0]
    fp = np.isin(t, [FOOTPRINT_LIGHT, FOOTPRINT_DARK]) & (t != floor)
    assert fp.sum() > 50
    # the same pixels are drawn (footprint and body; a texture value may equal the floor's by chance) and the body
    # is the same grey
    assert np.sum((a != floor) != (t != floor)) <= 2
    np.testing.assert_array_equal(a[t == BODY_GREY], t[t == BODY_GREY])
    assert a[fp].std() > 40                                               # structure on the footprint
    # camera and robot moved together (same relative pose): the floor changes, the footprint does not
    shift = np.array([5.3, 2.9, 0.0])
    b = texture.render(poses(camera=tuple(shift), others=(tuple(np.add(robot, shift)), (FAR, FAR, 0.0))))[0, 0]
    assert np.mean(b[fp] == a[fp]) > 0.99
    assert np.mean(b[~fp & (floor > 0)] == a[~fp & (floor > 0)]) < 0.2
    # the pattern turns with the robot's body
    c = texture.render(poses(others=((1.6, 0.4, 1.2), (FAR, FAR, 0.0))))[0, 0]
    assert np.mean(np.abs(c[fp].astype(int) - a[fp]) > 10) > 0.5
    with pytest.raises(ValueError, match="footprint"):
        ImageRenderer(SC, [1, 2], 64, footprint="dots")
