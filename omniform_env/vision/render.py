"""The paracatadioptric image each follower's camera sees, rendered batched over worlds and followers.

Every pixel of a square image looks along the ray of eq. (1): the ray through
image point (x, y) meets the ground plane at (lambda x, lambda y, Z_ground) with
lambda = Z_ground / z (:func:`~omniform_env.geometry.camera.back_project_to_ground`).
That pixel-to-ground map is a property of the camera alone, so it is computed
once (:class:`CameraRays`); a frame is then only the rigid motion of the map into
the world (two multiply-adds per pixel and coordinate, batched over cameras) and a lookup into a
periodic floor texture, plus the other robots drawn over it:

* the floor: band-limited noise on a torus of :data:`TEXTURE_PERIOD` mirror
  heights (lookups wrap), with copies pre-blurred for the pixels that see a large
  patch of floor (far away), so that the far floor is not aliased noise;
* every other robot: its footprint, a disk of the scenario's robot radius at ground
  height painted in its body frame (moving rigidly with it) with an eight-sector
  target (``footprint="target"``: corners at its centre and rim) or with the floor's
  texture at a higher contrast (``"texture"``: corners all over it), and its body, a cylinder of ``body_height``
  (the sensor's) in a plain grey, hiding the floor behind it; the nearest
  surface along the ray wins;
* dark (0): the blind disk r < r_min (the camera's own body) and everything
  beyond the horizon circle r = 1.

Pixel convention (the image insets' axes): column j grows with image x (the
follower's forward direction to the right), row i grows with -y, pixel centres at
x = -1 + (j + 1/2) 2 / S, y = 1 - (i + 1/2) 2 / S for an image of S x S pixels,
so the horizon circle is inscribed in the image. OpenCV's point coordinates are
(u, v) = (j, i) (:func:`image_to_pixel`, :func:`pixel_to_image`).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..extras import require
from ..geometry.camera import back_project_to_ground
from ..numerics import as_batch

__all__ = ["CameraRays", "ImageRenderer", "floor_texture", "pixel_grid", "image_to_pixel", "pixel_to_image",
           "TEXTURE_PERIOD", "TEXELS", "MAX_GROUND_RANGE", "FOOTPRINT_LIGHT", "FOOTPRINT_DARK", "BODY_GREY",
           "FOOTPRINT_CONTRAST"]

TEXTURE_PERIOD = 16.0
"""Side of the floor texture's torus [mirror heights]: the floor repeats every 16 mirror heights."""
TEXELS = 1024
"""Texels per side of the torus (a power of two: the wrap is a bit mask), 64 per mirror height."""
MAX_GROUND_RANGE = 64.0
"""Rays that meet the ground farther than this (just inside the horizon) are clamped to it [mirror heights]."""
FOOTPRINT_LIGHT, FOOTPRINT_DARK, BODY_GREY = 235, 20, 128
"""Grey levels of a robot's footprint target (two light, two dark quadrants) and of its body."""
FOOTPRINT_CONTRAST = 2.0
"""The ``"texture"`` footprint: the floor texture's contrast around mid-grey times this (clipped to 1 ... 255)."""
_FOOTPRINT_OFFSET = 5.37
"""Mirror heights between two robots' patches of the texture (the ``"texture"`` footprint)."""
_BLUR_TEXELS = (0.0, 1.5, 4.0, 10.0, 25.0)
"""Gaussian blur (texels, std) of the texture copies; a pixel uses the copy matching its floor footprint."""
_SUPERSAMPLE_REACH = 1.6
"""Pixels whose ground point lies within this many robot radii of a robot's centre are supersampled."""
_CHUNK_PIXELS = 1 << 18
"""Pixels per block of work: temporaries stay a few MB whatever the batch."""


def pixel_grid(size: int) -> np.ndarray:
    """Image coordinates (x, y) of every pixel centre of an ``size x size`` image, ``(size, size, 2)`` (module
    docstring).

    >>> pixel_grid(2)[0, 1].tolist()      # row 0, column 1: forward and left
    [0.5, 0.5]
    """
    c = -1.0 + (np.arange(size) + 0.5) * (2.0 / size)
    x = np.broadcast_to(c[None, :], (size, size))
    y = np.broadcast_to(-c[:, None], (size, size))
    return np.stack([x, y], -1)


def image_to_pixel(points, size: int) -> np.ndarray:
    """Image coordinates ``(..., 2)`` -> OpenCV point coordinates (u, v) = (column, row), ``(..., 2)``.

    >>> image_to_pixel([0.5, 0.5], 2).tolist()
    [1.0, 0.0]
    """
    p = as_batch(points, 2, "points")
    s = size / 2.0
    return np.stack([(p[..., 0] + 1.0) * s - 0.5, (1.0 - p[..., 1]) * s - 0.5], -1)


def pixel_to_image(uv, size: int) -> np.ndarray:
    """OpenCV point coordinates (u, v) ``(..., 2)`` -> image coordinates (x, y) ``(..., 2)``; inverse of
    :func:`image_to_pixel`.

    >>> pixel_to_image([1.0, 0.0], 2).tolist()
    [0.5, 0.5]
    """
    q = as_batch(uv, 2, "uv")
    s = 2.0 / size
    return np.stack([-1.0 + (q[..., 0] + 0.5) * s, 1.0 - (q[..., 1] + 0.5) * s], -1)


@functools.lru_cache(maxsize=4)
def floor_texture(seed: int = 0, texels: int = TEXELS, period: float = TEXTURE_PERIOD) -> np.ndarray:
    """The floor: ``(levels, texels, texels)`` uint8, band-limited noise on a torus, each level blurred more.

    Level 0 is a sum of five octaves of random-phase noise with wavelengths of
    1 down to 1/16 mirror heights (structure for the flow at every distance of
    the sensor annulus, near pixels seeing the fine octaves, far ones the coarse), mapped to grey
    levels 40 ... 215; level k is level 0
    blurred by ``_BLUR_TEXELS[k]`` texels. Periodic by construction (built in the
    Fourier domain), so a lookup modulo ``texels`` is seamless. Cached (read only).
    """
    rng = np.random.default_rng(seed)
    f = np.fft.fftfreq(texels, d=period / texels)                           # cycles per mirror height
    k = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    spectrum = np.zeros_like(k)
    for wavelength, weight in ((1.0, 1.0), (0.5, 0.8), (0.25, 0.6), (0.125, 0.5), (0.0625, 0.4)):
        k0 = 1.0 / wavelength
        spectrum += weight * np.exp(-0.5 * ((k - k0) / (0.35 * k0)) ** 2)
    noise = np.fft.fft2(rng.standard_normal((texels, texels)))
    levels = []
    for blur in _BLUR_TEXELS:
        g = np.exp(-2.0 * (np.pi * blur * f * (period / texels)) ** 2)      # Gaussian of std `blur` texels
        img = np.fft.ifft2(noise * spectrum * g[:, None] * g[None, :]).real
        levels.append(img)
    # every copy keeps level 0's contrast (+-3 std -> 40 ... 215): far floor is as trackable as near floor
    out = np.stack([np.clip(128.0 + 87.5 / (3.0 * img.std()) * img, 0, 255) for img in levels])
    out = np.round(out).astype(np.uint8)
    out.flags.writeable = False
    return out


def _remap_flat(cv2, tex: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``cv2.remap`` (bilinear, wrapping) of any number of lookups: OpenCV's maps are at most 32767 wide, so fold
    them."""
    shape, n = cols.shape, cols.size
    width = 1024
    pad = -n % width
    mx = np.concatenate([cols.reshape(-1), np.zeros(pad, np.float32)]).reshape(-1, width)
    my = np.concatenate([rows.reshape(-1), np.zeros(pad, np.float32)]).reshape(-1, width)
    out = np.empty((0, width), np.uint8)
    for lo in range(0, mx.shape[0], 32000):                                  # rows too
        out = np.concatenate([out, cv2.remap(tex, mx[lo:lo + 32000], my[lo:lo + 32000], cv2.INTER_LINEAR,
                                             borderMode=cv2.BORDER_WRAP)])
    return out.reshape(-1)[:n].reshape(shape)


class CameraRays:
    """The fixed pixel-to-ground map of one camera: eq. (1) back-projected to the floor, per pixel.

    ``size``: pixels per side; ``z_ground < 0``; ``r_min``: the blind disk's image
    radius. Attributes (flat over the ``size * size`` pixels, row-major):
    ``ground (2, P)`` float32, the ray's ground point (X, Y) in the camera frame
    (clamped to :data:`MAX_GROUND_RANGE`, zero where dark); ``rho (P,)`` its ground
    distance; ``direction (2, P)`` the unit bearing; ``floor (P,)`` True where the
    pixel sees the floor (r_min <= r < 1); ``level_continuous (P,)`` the texture
    level (fractional) whose blur matches the pixel's floor footprint
    (:func:`floor_texture`), ``level (P,)`` the copy a nearest lookup uses.
    """

    def __init__(self, size: int, z_ground: float, r_min: float):
        self.size = size = int(size)
        if size < 2:
            raise ValueError(f"image size must be >= 2 pixels, got {size!r}")
        self.z_ground = float(z_ground)
        p = pixel_grid(size).reshape(-1, 2)
        r = np.sqrt((p ** 2).sum(-1))
        self.radius = r
        self.floor = (r >= r_min) & (r < 1.0)
        inside = np.where(self.floor[:, None], p, 0.5)                       # a harmless pixel where dark
        g = back_project_to_ground(inside, self.z_ground)[:, :2]
        rho = np.sqrt((g ** 2).sum(-1))
        clamp = np.minimum(1.0, MAX_GROUND_RANGE / np.maximum(rho, 1e-12))
        g = np.where(self.floor[:, None], g * clamp[:, None], 0.0)
        self.rho = np.where(self.floor, rho * clamp, 0.0).astype(np.float32)
        self.ground = np.ascontiguousarray(g.T).astype(np.float32)
        unit = np.where(self.floor[:, None], p / np.maximum(r, 1e-12)[:, None], 0.0)
        self.direction = np.ascontiguousarray(unit.T).astype(np.float32)
        # a pixel's floor footprint: d rho / d r times the pixel side, radially (tangentially rho / r times it)
        h = abs(self.z_ground)
        rr = np.minimum(r, 0.999)
        radial = h * 2.0 * (1.0 + rr * rr) / (1.0 - rr * rr) ** 2 * (2.0 / size)
        tangential = h * 2.0 / (1.0 - rr * rr) * (2.0 / size)
        footprint_texels = np.maximum(radial, tangential) * (TEXELS / TEXTURE_PERIOD)
        blur = np.asarray(_BLUR_TEXELS)
        # a pixel averages its floor footprint (the radial side, the longer: no aliasing along it): the blur
        # it needs is half that, as a continuous level between the texture's copies (blended when bilinear)
        self.level_continuous = np.interp(footprint_texels / 2.0, blur, np.arange(len(blur)))
        self.level = np.clip(np.ceil(self.level_continuous - 0.25), 0, len(blur) - 1).astype(np.int32)


class ImageRenderer:
    """Renders every follower's paracatadioptric image, ``(W, F, size, size)`` uint8 (module docstring).

    ``scenario``: the :class:`~omniform_env.sim.scenario.Scenario` (z_ground,
    r_min, robot radius); ``follower_index (F,)``: the robots that carry the
    cameras; ``size``: pixels per side; ``body_height``: the robots' body height
    [mirror heights] (the sensor's ``body_height``); ``texture_seed``: the floor;
    ``interpolation``: ``"nearest"`` texel (NumPy) or ``"bilinear"`` (``cv2.remap``,
    the ``vision`` extra); ``supersample``: k x k samples per pixel for the robots
    (their edges antialiased; the floor is band-limited already); ``footprint``:
    ``"target"`` or ``"texture"`` (module docstring; :meth:`_footprint_texture`).

    :meth:`render` takes the world poses ``(W, N, 3)`` and returns the images.
    Per frame the cost is the rigid motion of the fixed ground map (broadcast
    multiply-adds; a (2, 3) x (3, P) matmul per camera was 4x slower, BLAS being
    poor at an inner size of 3) and one texture gather per pixel; each other
    robot costs only the pixels of its bearing wedge (the floor pixels are sorted
    by azimuth once, a wedge is a range of that order).
    """

    def __init__(self, scenario, follower_index, size: int = 128, body_height: float = 1.0, texture_seed: int = 0,
                 interpolation: str = "nearest", supersample: int = 1, footprint: str = "target"):
        if footprint not in ("target", "texture"):
            raise ValueError(f"footprint must be 'target' or 'texture', got {footprint!r}")
        self.footprint = footprint
        if interpolation not in ("nearest", "bilinear"):
            raise ValueError(f"interpolation must be 'nearest' or 'bilinear', got {interpolation!r}")
        self.interpolation = interpolation
        self.supersample = int(supersample)
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample!r}")
        self.cv2 = require("cv2", "vision") if interpolation == "bilinear" else None
        self.scenario = scenario
        self.follower_index = np.asarray(follower_index, dtype=np.int64)
        self.rays = rays = CameraRays(size, scenario.z_ground, scenario.r_min)
        self.size = rays.size
        self.body_height = float(body_height)
        if not (self.body_height >= 0.0 and math.isfinite(self.body_height)):
            raise ValueError(f"body_height must be >= 0, got {body_height!r}")
        self.radius = float(scenario.robot_radius)
        tex = floor_texture(texture_seed)
        self._texture_levels = tex
        self._shift = int(round(math.log2(TEXELS)))
        if 1 << self._shift != TEXELS:
            raise ValueError("TEXELS must be a power of two")
        # the texture levels, then one all-dark level for the pixels that see no floor: one flat table
        self.texture = np.concatenate([tex.reshape(-1), np.zeros(TEXELS * TEXELS, np.uint8)])
        self._level_offset = np.where(rays.floor, rays.level, tex.shape[0]).astype(np.int32) * (TEXELS * TEXELS)
        # homogeneous ground points in texels: (3, P) = (X, Y, 1) * (scale, scale, 1)
        s = TEXELS / TEXTURE_PERIOD
        self._ground_texels = (rays.ground[0] * np.float32(s), rays.ground[1] * np.float32(s))   # (P,) each
        # the floor pixels in azimuth order, twice round (a robot's bearing wedge is one range of it)
        floor = np.flatnonzero(rays.floor)
        az = np.arctan2(rays.direction[1, floor], rays.direction[0, floor]).astype(np.float64)
        order = np.argsort(az, kind="stable")
        self._azimuth = np.concatenate([az[order], az[order] + 2.0 * np.pi])
        self._by_azimuth = np.concatenate([floor[order], floor[order]])
        # texel coordinates stay positive: the camera's own position enters modulo the torus, plus this offset
        self._texel_offset = float(TEXELS * (int(math.ceil(MAX_GROUND_RANGE * s / TEXELS)) + 1))
        self._low = max(1.0 - self.body_height / abs(float(scenario.z_ground)), 0.0)
        k = self.supersample
        self._pixel_xy = pixel_grid(self.size).reshape(-1, 2)
        a = ((np.arange(k) + 0.5) / k - 0.5) * (2.0 / self.size)
        self._sub_offsets = np.stack(np.meshgrid(a, a, indexing="ij"), -1).reshape(-1, 2)
        if interpolation == "bilinear":
            # the floor pixels grouped by the lower of their two texture levels: each level is one cv2.remap of a
            # contiguous block, blended with the next level by fixed per-pixel weights (no seams where levels change)
            floor_px = np.flatnonzero(rays.floor)
            low = np.minimum(np.floor(rays.level_continuous[floor_px]), tex.shape[0] - 2).astype(np.int64)
            order = np.argsort(low, kind="stable")
            self._level_order = floor_px[order]
            self._level_bounds = np.searchsorted(low[order], np.arange(tex.shape[0]))
            self._level_weight = (rays.level_continuous[floor_px][order] - low[order]).astype(np.float32)
            self._levels = [np.ascontiguousarray(level) for level in tex]
            order = self._level_order
            self._ordered_texels = (self._ground_texels[0][order], self._ground_texels[1][order])

    def render(self, poses, out: np.ndarray | None = None) -> np.ndarray:
        """Images ``(W, F, size, size)`` uint8 of the cameras on ``poses (W, N, 3)`` (world X, Y, theta)."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[-1] != 3:
            raise ValueError(f"poses must have shape (W, N, 3), got {poses.shape}")
        W, N = poses.shape[:2]
        F = len(self.follower_index)
        P = self.size * self.size
        if out is None:
            out = np.empty((W, F, self.size, self.size), np.uint8)
        elif out.shape != (W, F, self.size, self.size) or out.dtype != np.uint8:
            raise ValueError(f"out must be a uint8 array of shape {(W, F, self.size, self.size)}")
        flat = out.reshape(W * F, P)
        cams = poses[:, self.follower_index].reshape(W * F, 3)
        step = max(1, _CHUNK_PIXELS // P)
        for lo in range(0, W * F, step):
            c = slice(lo, min(lo + step, W * F))
            if self.interpolation == "bilinear":
                self._floor_bilinear(cams[c], flat[c])
            else:
                self._floor(cams[c], flat[c])
            self._robots(cams[c], poses, np.arange(c.start, c.stop), flat[c])
        return out

    def _floor(self, cams: np.ndarray, out: np.ndarray) -> None:
        """The floor texture under every pixel of cameras ``cams (n, 3)``, written into ``out (n, P)``."""
        s = TEXELS / TEXTURE_PERIOD
        c, sn = np.cos(cams[:, 2]), np.sin(cams[:, 2])
        # world texel coordinates = R(theta) ground + position, the position taken modulo the torus
        offset = np.mod(cams[:, :2] * s, TEXELS) + self._texel_offset
        gx, gy = self._ground_texels
        coef_x = np.stack([c, sn], -1).astype(np.float32)[:, :, None]          # (n, 2, 1): u, v rows
        coef_y = np.stack([-sn, c], -1).astype(np.float32)[:, :, None]
        uv = np.multiply(coef_x, gx)                                           # (n, 2, P) texels, > 0
        tmp = np.multiply(coef_y, gy)
        uv += tmp
        uv += offset.astype(np.float32)[:, :, None]
        iuv = uv.astype(np.int32)                                              # truncation = floor (positive)
        iuv &= TEXELS - 1
        idx = iuv[:, 0]
        idx <<= self._shift
        idx |= iuv[:, 1]
        idx += self._level_offset
        np.take(self.texture, idx, out=out)

    def _floor_bilinear(self, cams: np.ndarray, out: np.ndarray) -> None:
        """As :meth:`_floor`, interpolated bilinearly by ``cv2.remap`` (wrapping border: the torus)."""
        cv2 = self.cv2
        s = TEXELS / TEXTURE_PERIOD
        c, sn = np.cos(cams[:, 2]), np.sin(cams[:, 2])
        offset = np.mod(cams[:, :2] * s, TEXELS)
        gx, gy = self._ordered_texels
        f32 = np.float32
        # texture rows follow world X, columns world Y (as in _floor)
        rows = np.multiply(c.astype(f32)[:, None], gx)
        rows -= sn.astype(f32)[:, None] * gy
        rows += offset[:, 0].astype(f32)[:, None]
        cols = np.multiply(sn.astype(f32)[:, None], gx)
        cols += c.astype(f32)[:, None] * gy
        cols += offset[:, 1].astype(f32)[:, None]
        values = np.empty(rows.shape, np.uint8)
        for level in range(len(self._levels) - 1):                             # a few fixed blocks of pixels
            a, b = self._level_bounds[level], self._level_bounds[level + 1]
            if b > a:
                lo = _remap_flat(cv2, self._levels[level], cols[:, a:b], rows[:, a:b]).astype(np.float32)
                hi = _remap_flat(cv2, self._levels[level + 1], cols[:, a:b], rows[:, a:b]).astype(np.float32)
                hi -= lo
                hi *= self._level_weight[a:b]
                hi += lo
                np.rint(hi, out=hi)
                values[:, a:b] = hi
        out[:] = 0
        out[:, self._level_order] = values

    def _robots(self, cams: np.ndarray, poses: np.ndarray, cam_ids: np.ndarray, out: np.ndarray) -> None:
        """Draw every other robot's footprint and body over ``out (n, P)`` for cameras ``cam_ids`` (nearest surface
        wins).

        Only the pixels in a robot's bearing wedge (half-angle asin(R / distance))
        are looked at: the floor pixels sorted by azimuth once, each wedge is a
        range of that order.
        """
        F = len(self.follower_index)
        n = cams.shape[0]
        N = poses.shape[1]
        R = self.radius
        world = cam_ids // F
        rob = poses[world]                                                     # (n, N, 3)
        dx, dy = rob[..., 0] - cams[:, None, 0], rob[..., 1] - cams[:, None, 1]
        c, s = np.cos(cams[:, 2])[:, None], np.sin(cams[:, 2])[:, None]
        cx, cy = c * dx + s * dy, -s * dx + c * dy                             # centres in the camera frame, (n, N)
        heading = rob[..., 2] - cams[:, None, 2]
        d2 = cx * cx + cy * cy
        own = self.follower_index[cam_ids % F]
        # no drawing for the camera's own body, nor for a robot overlapping the camera (it hides nothing)
        draw = (np.arange(N)[None, :] != own[:, None]) & (d2 >= (2.0 * R) ** 2)
        if not draw.any():
            return
        bearing = np.arctan2(cy, cx)                                            # in [-pi, pi]
        half = np.arcsin(np.minimum(R / np.sqrt(np.maximum(d2, 1e-24)), 1.0)) * 1.0001
        lo_angle = np.where(bearing - half < -np.pi, bearing + 2 * np.pi, bearing) - half
        lo = np.searchsorted(self._azimuth, lo_angle, "left")
        hi = np.searchsorted(self._azimuth, lo_angle + 2.0 * half, "right")
        count = np.where(draw, hi - lo, 0).ravel()
        total = int(count.sum())
        if total == 0:
            return
        pair = np.repeat(np.arange(n * N), count)
        pos = np.arange(total) - np.repeat(np.cumsum(count) - count, count) + np.repeat(lo.ravel(), count)
        pix = self._by_azimuth[pos]
        cam, robot = pair // N, pair % N
        ux, uy = self.rays.direction[0, pix].astype(np.float64), self.rays.direction[1, pix].astype(np.float64)
        rho = self.rays.rho[pix].astype(np.float64)
        flat = out.reshape(-1)
        P = out.shape[1]
        S2 = self.supersample ** 2
        if S2 > 1:
            # the pixels around a footprint get k x k samples (antialiased edges and sectors); keep their floor
            ccx, ccy = cx[cam, robot], cy[cam, robot]
            near = (rho * ux - ccx) ** 2 + (rho * uy - ccy) ** 2 < (_SUPERSAMPLE_REACH * R) ** 2
            near_pix, near_pair = pix[near], pair[near]
            floor_values = flat[cam[near] * P + near_pix].astype(np.float64)
        key, value = self._nearest_surface(ux, uy, rho, cam, robot, cx, cy, heading, pix, P,
                                           self.rays.level_continuous[pix])
        flat[key] = np.rint(value)
        if S2 == 1 or not near.any():
            return
        E = near_pix.size
        pix_s, pair_s = np.repeat(near_pix, S2), np.repeat(near_pair, S2)
        sub = np.tile(np.arange(S2), E)
        xy = self._pixel_xy[pix_s] + self._sub_offsets[sub]
        r = np.sqrt((xy ** 2).sum(-1))
        inside = r < 0.999
        r = np.where(inside, r, 0.5)
        h = abs(float(self.scenario.z_ground))
        rho_s = np.where(inside, np.minimum(h * 2.0 * r / (1.0 - r * r), MAX_GROUND_RANGE), 0.0)
        cam_s, robot_s = pair_s // N, pair_s % N
        key, value = self._nearest_surface(xy[:, 0] / r, xy[:, 1] / r, rho_s, cam_s, robot_s, cx, cy, heading,
                                           pix_s * S2 + sub, P * S2, self.rays.level_continuous[pix_s])
        # a pixel is the mean of its samples: the robot's where a sample hits it, the floor's elsewhere
        near_keys, first = np.unique(cam[near] * P + near_pix, return_index=True)
        floor_of = floor_values[first]
        flat[near_keys] = floor_of.astype(np.uint8)
        pixels, inverse = np.unique(key // S2, return_inverse=True)
        drawn = np.bincount(inverse, weights=value)
        count = np.bincount(inverse)
        floor = floor_of[np.searchsorted(near_keys, pixels)]
        flat[pixels] = np.rint((drawn + (S2 - count) * floor) / S2).astype(np.uint8)

    def _nearest_surface(self, ux, uy, rho, cam, robot, cx, cy, heading, sample, samples_per_camera, level):
        """For rays ``(ux, uy)`` with ground distance ``rho`` of cameras ``cam`` against ``robot``: the nearest robot
        surface.

        Returns ``(key, value)``: the flat sample index ``cam * samples_per_camera + sample``
        of every ray that hits a footprint or a body, and its grey level (nearest hit per sample).
        """
        R = self.radius
        ccx, ccy = cx[cam, robot], cy[cam, robot]
        along = ux * ccx + uy * ccy
        perp2 = (uy * ccx - ux * ccy) ** 2
        chord = np.sqrt(np.maximum(R * R - perp2, 0.0))
        s_in, s_out = along - chord, along + chord
        gx, gy = rho * ux - ccx, rho * uy - ccy                                 # ground point from the centre
        on_footprint = (gx * gx + gy * gy < R * R) & (rho > 0.0)
        body = ~on_footprint & (perp2 < R * R) & (s_in < rho) & (s_out > rho * self._low) & (s_out > 0.0)
        hit = on_footprint | body
        h = heading[cam, robot]
        ch, sh = np.cos(h), np.sin(h)
        bx, by = ch * gx + sh * gy, -sh * gx + ch * gy                         # body frame of the robot
        if self.footprint == "texture":
            fp_value = self._footprint_texture(bx, by, robot, level)
        else:
            light = (bx * by >= 0.0) ^ (np.abs(bx) >= np.abs(by))               # eight 45-degree sectors
            fp_value = np.where(light, FOOTPRINT_LIGHT, FOOTPRINT_DARK)
        value = np.where(on_footprint, fp_value, BODY_GREY)
        depth = np.where(on_footprint, rho, np.maximum(np.maximum(s_in, rho * self._low), 0.0))
        key = cam[hit] * samples_per_camera + sample[hit]
        depth, value = depth[hit], value[hit]
        order = np.lexsort((depth, key))                                       # per sample, nearest first
        key, value = key[order], value[order]
        first = np.ones(key.size, bool)
        first[1:] = key[1:] != key[:-1]
        return key[first], value[first]

    def _footprint_texture(self, bx, by, robot, level):
        """Grey levels of the ``"texture"`` footprint at body-frame points ``(bx, by)`` [mirror heights] of ``robot``.

        The floor's texture (at the pixel's continuous ``level``, the blur of its floor footprint) read bilinearly in
        the robot's body frame, each robot at its own offset into the torus, contrast stretched by
        :data:`FOOTPRINT_CONTRAST` around mid-grey: corners everywhere on the footprint, stronger than the
        floor's (so the corner search picks them), moving rigidly with the robot.
        """
        T = TEXELS
        s = T / TEXTURE_PERIOD
        shift = (np.asarray(robot, np.float64) * _FOOTPRINT_OFFSET + 0.5 * _FOOTPRINT_OFFSET) * s
        u = np.mod(bx * s + shift, T)
        v = np.mod(by * s + 0.61 * shift, T)
        iu, iv = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
        fu, fv = u - iu, v - iv
        iu, iv = iu & (T - 1), iv & (T - 1)                                    # u, v < T but rounding may give T
        i1, j1 = (iu + 1) & (T - 1), (iv + 1) & (T - 1)
        flat = self._texture_levels.reshape(-1)
        # the two texture copies around the pixel's continuous level, blended as the floor's are (no jump in
        # blur when the robot crosses from one copy's pixels to the next)
        lc = np.asarray(level, np.float64)
        low = np.minimum(np.floor(lc), self._texture_levels.shape[0] - 2).astype(np.int64)
        w = np.clip(lc - low, 0.0, 1.0)
        t = 0.0
        for lev, weight in ((low, 1.0 - w), (low + 1, w)):
            base = lev * (T * T)
            t = t + weight * (flat[base + iu * T + iv] * ((1 - fu) * (1 - fv))
                              + flat[base + iu * T + j1] * ((1 - fu) * fv)
                              + flat[base + i1 * T + iv] * (fu * (1 - fv)) + flat[base + i1 * T + j1] * (fu * fv))
        return np.clip(128.0 + FOOTPRINT_CONTRAST * (t - 128.0), 1.0, 255.0)
