"""Simulated vision: trackable points, a feature-tracking sensor, and the perception pipeline.

Three pieces, all batched over worlds and followers (no Python loop over
worlds, robots or points on the step path):

* the **scene**: static floor features procedurally generated around every
  camera (one jittered point per cell of a grid hashed by cell index, so the
  floor is the same wherever the robots drive) and points on every robot's
  footprint at ground height (a fixed sunflower pattern in the body frame);
* the **sensor** (:class:`FeatureSensor`): what each follower's camera tracks.
  A point is measured in a frame when it lies in the annulus
  ``r_min <= |p| < r_max``, is not hidden by another robot's body and is not
  dropped; a track is usable when it has been measured in every frame of the
  window. Pixel noise, outliers and drop-outs are counter-based pseudo-random
  functions of (world, camera, feature, step), so a feature seen in several
  windows carries the same measurement in each, as with a real tracker.
  Flows are finite differences of the measured pixels over one step;
* the **pipeline** (:class:`VisionPipeline`): from the tracked points alone,
  the static-ground consensus (eq. 14, :func:`perception.static_ground_consensus`),
  the followed robot's group (the points the consensus does not explain, grouped
  by image proximity, the group nearest the robot's predicted pixel, checked by a
  rigid-motion fit), its pixel, flow, G d (eq. 15) and a validity flag. The
  association is given once at reset (the followed robot's pixel) and kept by
  tracking; the world state is never read afterwards.

Sensor parameters (the scenario's ``sensor`` block) and their defaults are in
:data:`SENSOR_DEFAULTS`; :class:`SensorConfig` validates them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .camera import image_radius_to_ground_distance, interaction_matrices, project
from .perception import ego_motion, static_ground_consensus

__all__ = [
    "SENSOR_DEFAULTS",
    "SensorConfig",
    "FeatureSensor",
    "VisionPipeline",
    "features_layout",
    "HEADER_FIELDS",
]

# name: (default, description). Pixels are 1 / resolution of the image diameter (the horizon).
SENSOR_DEFAULTS: dict[str, tuple] = {
    "resolution": (512, "pixels across the image of the horizon circle; 1 px = 2 / resolution"),
    "quantization_px": (0.125, "tracked positions are rounded to this step [px] (0: off)"),
    "pixel_noise_px": (0.1, "std of tracked position noise per frame and axis [px]"),
    "flow_noise": (0.0, "extra std added to each flow component [image units / s]"),
    "outlier_fraction": (0.01, "probability that a measurement is a mismatch"),
    "outlier_px": (5.0, "std of a mismatch's position error [px]"),
    "dropout": (0.01, "probability per frame that a track is lost (re-acquired next frame, new track)"),
    "window": (5, "frames m of flow per track (eq. 3)"),
    "texture_density": (1.0, "floor features per square mirror height"),
    "max_range": (12.0, "floor features are generated up to this ground distance [mirror heights]"),
    "robot_points": (16, "trackable points on each robot's footprint"),
    "body_height": (1.0, "robot body height hiding the floor behind it [mirror heights]"),
    "max_features": (256, "K: tracked points reported per follower (features mode)"),
    "gate": (0.05, "image distance within which the followed robot is searched around its prediction"),
    "min_group_size": (3, "fewest points that make a robot"),
    "n_hypotheses": (64, "random pairs tried by the static-ground consensus"),
}

HEADER_FIELDS = {
    "desired": slice(0, 2),
    "last_command": slice(2, 4),
    "cue": slice(4, 6),
    "cue_valid": slice(6, 7),
    "frames": slice(7, 8),
}
HEADER_SIZE = 8


@dataclass(frozen=True)
class SensorConfig:
    """Validated sensor parameters (see :data:`SENSOR_DEFAULTS` for meaning and units)."""

    resolution: int = 512
    quantization_px: float = 0.125
    pixel_noise_px: float = 0.1
    flow_noise: float = 0.0
    outlier_fraction: float = 0.01
    outlier_px: float = 5.0
    dropout: float = 0.01
    window: int = 5
    texture_density: float = 1.0
    max_range: float = 12.0
    robot_points: int = 16
    body_height: float = 1.0
    max_features: int = 256
    gate: float = 0.05
    min_group_size: int = 3
    n_hypotheses: int = 64

    @classmethod
    def from_dict(cls, sensor: dict | None) -> "SensorConfig":
        """Build from a ``sensor`` block; unknown keys and bad values raise ``ValueError`` naming the key."""
        sensor = dict(sensor or {})
        unknown = sorted(set(sensor) - set(SENSOR_DEFAULTS))
        if unknown:
            raise ValueError(f"unknown key sensor.{unknown[0]} (allowed: {', '.join(SENSOR_DEFAULTS)})")
        out = {}
        for key, (default, _) in SENSOR_DEFAULTS.items():
            value = sensor.get(key, default)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"sensor.{key} must be a finite number, got {value!r}")
            if isinstance(default, int):
                if int(value) != value:
                    raise ValueError(f"sensor.{key} must be an integer, got {value!r}")
                value = int(value)
            else:
                value = float(value)
            out[key] = value
        positive = ("resolution", "window", "texture_density", "max_range", "robot_points",
                    "max_features", "gate", "min_group_size", "n_hypotheses")
        for key in positive:
            if out[key] <= 0:
                raise ValueError(f"sensor.{key} must be > 0, got {out[key]!r}")
        for key in ("quantization_px", "pixel_noise_px", "flow_noise", "outlier_px", "body_height"):
            if out[key] < 0:
                raise ValueError(f"sensor.{key} must be >= 0, got {out[key]!r}")
        for key in ("outlier_fraction", "dropout"):
            if not 0.0 <= out[key] < 1.0:
                raise ValueError(f"sensor.{key} must be in [0, 1), got {out[key]!r}")
        return cls(**out)

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def pixel(self) -> float:
        """One pixel in image units."""
        return 2.0 / self.resolution


def features_layout(config: SensorConfig) -> tuple[int, int]:
    """(K, per-point size) of the features observation: pixel (2), flows (2m), valid (1)."""
    return config.max_features, 2 + 2 * config.window + 1


# ----------------------------------------------------------------------------- counter-based noise

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = x + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def _hash(*keys) -> np.ndarray:
    """Hash of broadcast integer key arrays (a loop over the few keys, not over points)."""
    h = np.uint64(0)
    for k in keys:
        h = _mix(np.asarray(h, dtype=np.uint64) ^ np.asarray(k).astype(np.uint64))
    return h


def _uniform(h: np.ndarray, channel: int) -> np.ndarray:
    """U[0, 1) from a hash and a channel number."""
    return (_mix(h ^ np.uint64(channel * 0x1000193 + 7)) >> np.uint64(11)).astype(np.float64) * 2.0 ** -53


def _normal(h: np.ndarray, channel: int) -> np.ndarray:
    """N(0, 1) by Box-Muller from two uniforms of ``h``."""
    u1 = 1.0 - _uniform(h, 2 * channel)          # (0, 1]: log is finite
    u2 = _uniform(h, 2 * channel + 1)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


# channels of the per-measurement randomness
_CH_NOISE, _CH_DROP, _CH_OUTLIER, _CH_OUT_ERR, _CH_FLOW = 1, 3, 4, 5, 7
_CH_PRIORITY, _CH_ORDER, _CH_FLOOR = 9, 10, 11


def _sunflower(n: int, radius: float) -> np.ndarray:
    """``n`` points spread evenly over a disk (Vogel's spiral), ``(n, 2)``."""
    j = np.arange(n) + 0.5
    r = radius * np.sqrt(j / n)
    a = j * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)


def _to_frame(pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """World points ``xy`` in the frame of ``pose`` (X, Y, theta): R^T (q - T), broadcast."""
    dx = xy[..., 0] - pose[..., 0]
    dy = xy[..., 1] - pose[..., 1]
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy], -1)


# ----------------------------------------------------------------------------- sensor


class FeatureSensor:
    """Tracked points of every follower's camera in a batched :class:`~omniform_env.world.FormationWorld`.

    Call :meth:`reset` after the world's reset and :meth:`measure` after every
    reset and step; it returns the features of each follower:
    ``points (W, F, K, 2 + 2m + 1)`` = current pixel, m flows (oldest first,
    zero where the window is not yet full), valid flag; and ``frames (W,)``, the
    number of valid flow frames (0 right after reset, then up to m). Points are
    in an order that carries no label (shuffled every step); padding rows are
    all zero with valid = 0.
    """

    def __init__(self, world, config: SensorConfig):
        self.world = world
        self.config = cfg = config
        sc = world.scenario
        self.m = cfg.window
        W, N = world.num_worlds, world.num_robots
        self.key = np.zeros(W, dtype=np.uint64)
        self.history = np.zeros((W, self.m + 1, N, 3))
        self.steps = np.zeros((W, self.m + 1), dtype=np.int64)
        self.frames = np.zeros(W, dtype=np.int64)         # valid slots - 1 = valid flow frames
        self.last_step = np.full(W, -1, dtype=np.int64)
        self.cell = 1.0 / math.sqrt(cfg.texture_density)
        reach = min(float(image_radius_to_ground_distance(sc.r_max, sc.z_ground)), cfg.max_range)
        g = int(math.ceil(reach / self.cell)) + 2
        gx, gy = np.meshgrid(np.arange(-g, g + 1), np.arange(-g, g + 1), indexing="ij")
        offsets = np.stack([gx.ravel(), gy.ravel()], -1)
        self.offsets = offsets[np.linalg.norm(offsets, axis=1) * self.cell <= reach + 2 * self.cell]
        self.reach = reach
        self.body = _sunflower(cfg.robot_points, 0.9 * sc.robot_radius)
        R = cfg.robot_points
        self.robot_of_point = np.repeat(np.arange(N), R)                     # (N R,)
        self.robot_ids = (np.uint64(1) << np.uint64(62)) + np.arange(N * R, dtype=np.uint64)

    @property
    def num_points(self) -> int:
        return len(self.offsets) + self.world.num_robots * self.config.robot_points

    def reset(self, rng: np.random.Generator, mask: np.ndarray | None = None) -> None:
        idx = np.arange(self.world.num_worlds) if mask is None else np.flatnonzero(mask)
        self.key[idx] = rng.integers(0, 2 ** 63, size=idx.size, dtype=np.uint64)
        self.history[idx] = self.world.poses[idx, None]
        self.steps[idx] = self.world.step_count[idx, None]
        self.frames[idx] = 0
        self.last_step[idx] = self.world.step_count[idx]

    def _record(self) -> None:
        """Push the current poses into the window of worlds that stepped since the last call."""
        moved = self.world.step_count != self.last_step
        if not moved.any():
            return
        rolled = np.concatenate([self.history[:, 1:], self.world.poses[:, None]], axis=1)
        steps = np.concatenate([self.steps[:, 1:], self.world.step_count[:, None]], axis=1)
        self.history = np.where(moved[:, None, None, None], rolled, self.history)
        self.steps = np.where(moved[:, None], steps, self.steps)
        self.frames = np.where(moved, np.minimum(self.frames + 1, self.m), self.frames)
        self.last_step = self.world.step_count.copy()

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        self._record()
        w, cfg, sc = self.world, self.config, self.world.scenario
        W, F, N, m = w.num_worlds, w.num_followers, w.num_robots, self.m
        S = m + 1
        cams = self.history[:, :, w.follower_index]                         # (W, S, F, 3)
        key = self.key[:, None, None]                                       # (W, 1, 1)
        fidx = np.arange(F)[None, :, None]

        # floor features around each camera's current position: (W, F, Pf)
        base = np.floor(cams[:, -1, :, :2] / self.cell).astype(np.int64)    # (W, F, 2)
        cells = base[:, :, None, :] + self.offsets[None, None]               # (W, F, Pf, 2)
        cell_hash = _hash(key, cells[..., 0], cells[..., 1])
        floor_xy = (cells + np.stack([_uniform(cell_hash, _CH_FLOOR), _uniform(cell_hash, _CH_FLOOR + 1)],
                                     -1)) * self.cell
        Pf = floor_xy.shape[2]

        # robot footprint points in the world at every slot: (W, S, N R, 2)
        pose = self.history[:, :, self.robot_of_point]                      # (W, S, NR, 3)
        c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
        bx, by = np.tile(self.body[:, 0], N), np.tile(self.body[:, 1], N)
        robot_xy = np.stack([pose[..., 0] + c * bx - s * by, pose[..., 1] + s * bx + c * by], -1)

        # everything in each camera's frame at each slot: (W, F, S, P, 2)
        cam = np.swapaxes(cams, 1, 2)[:, :, :, None, :]                       # (W, F, S, 1, 3)
        q_floor = _to_frame(cam, floor_xy[:, :, None, :, :])
        q_robot = _to_frame(cam, robot_xy[:, None])
        q = np.concatenate([q_floor, np.broadcast_to(q_robot, (W, F, S) + q_robot.shape[-2:])], axis=3)
        P = q.shape[3]
        ids = np.concatenate([cell_hash, np.broadcast_to(self.robot_ids, (W, F, len(self.robot_ids)))], -1)
        owner = np.concatenate([np.full(Pf, -1), self.robot_of_point])       # robot a point is on
        own = owner[None, :] == w.follower_index[:, None]                     # (F, P): own body

        pts3 = np.concatenate([q, np.full(q.shape[:-1] + (1,), sc.z_ground)], -1)
        pix = project(pts3)                                                  # (W, F, S, P, 2)
        r = np.linalg.norm(pix, axis=-1)
        seen = (r >= sc.r_min) & (r < sc.r_max) & ~own[None, :, None, :]

        # occlusion: the ray from the camera to a floor point passes through another robot's body
        centres = _to_frame(cam, self.history[:, None, :, :, :2])           # (W, F, S, N, 2)
        rho = np.linalg.norm(q, axis=-1)                                      # (W, F, S, P)
        qhat = q / np.maximum(rho, 1e-12)[..., None]
        along = np.einsum("wfspk,wfsnk->wfspn", qhat, centres)
        perp2 = (centres ** 2).sum(-1)[:, :, :, None, :] - along ** 2
        R = sc.robot_radius
        low = rho[..., None] * max(1.0 - cfg.body_height / abs(sc.z_ground), 0.0)
        hides = (perp2 < R * R) & (along - R < rho[..., None]) & (along + R > low) & (along > -R)
        other = (owner[:, None] != np.arange(N)[None, :])                     # a robot does not hide itself
        camera_robot = np.arange(N)[None, :] == w.follower_index[:, None]    # (F, N): nor the camera's own
        # robots may drive through each other (collisions off): an overlapping body hides nothing
        apart = (centres ** 2).sum(-1) >= (2.0 * R) ** 2                      # (W, F, S, N)
        hides &= other[None, None, None] & ~camera_robot[None, :, None, None, :] & apart[:, :, :, None, :]
        seen &= ~hides.any(-1)

        # measurement randomness per (world, camera, feature, step)
        step = self.steps[:, None, :, None]                                   # (W, 1, S, 1)
        h = _hash(key[..., None], fidx[..., None], ids[:, :, None, :], step)  # (W, F, S, P)
        seen &= _uniform(h, _CH_DROP) >= cfg.dropout
        first = S - 1 - self.frames                                           # first valid slot (W,)
        in_window = np.arange(S)[None, :] >= first[:, None]                   # (W, S)
        tracked = np.all(seen | ~in_window[:, None, :, None], axis=2)         # (W, F, P)

        px = cfg.pixel
        noise = np.stack([_normal(h, _CH_NOISE), _normal(h, _CH_NOISE + 1)], -1) * (cfg.pixel_noise_px * px)
        bad = (_uniform(h, _CH_OUTLIER) < cfg.outlier_fraction)[..., None]
        mismatch = np.stack([_normal(h, _CH_OUT_ERR), _normal(h, _CH_OUT_ERR + 1)], -1) * (cfg.outlier_px * px)
        meas = pix + noise + np.where(bad, mismatch, 0.0)
        if cfg.quantization_px > 0:
            qstep = cfg.quantization_px * px
            meas = np.round(meas / qstep) * qstep
        flows = (meas[:, :, 1:] - meas[:, :, :-1]) / sc.dt                  # (W, F, m, P, 2)
        if cfg.flow_noise > 0:
            flows = flows + cfg.flow_noise * np.stack(
                [_normal(h[:, :, 1:], _CH_FLOW), _normal(h[:, :, 1:], _CH_FLOW + 1)], -1)
        frame_ok = in_window[:, 1:]                                           # (W, m)
        flows = np.where(frame_ok[:, None, :, None, None], flows, 0.0)

        self.last_tracked = tracked                                           # before the K budget
        # keep K points by a per-feature priority (no preference for robots), shuffle every step
        K = cfg.max_features
        base_h = _hash(key, fidx, ids)
        priority = np.where(tracked, _uniform(base_h, _CH_PRIORITY), 2.0)
        if P > K:
            chosen = np.argpartition(priority, K - 1, axis=-1)[..., :K]
        else:
            chosen = np.broadcast_to(np.arange(P), (W, F, P))
        order_key = _uniform(_hash(base_h, self.last_step[:, None, None]), _CH_ORDER)
        order_key = np.where(np.take_along_axis(tracked, chosen, -1),
                             np.take_along_axis(order_key, chosen, -1), 2.0)
        chosen = np.take_along_axis(chosen, np.argsort(order_key, axis=-1), -1)   # valid first, shuffled
        ok = np.take_along_axis(tracked, chosen, -1)
        cur = np.take_along_axis(meas[:, :, -1], chosen[..., None], 2)       # (W, F, K', 2)
        fl = np.take_along_axis(np.moveaxis(flows, 2, 3), chosen[..., None, None], 2)   # (W, F, K', m, 2)
        out = np.concatenate([cur, fl.reshape(fl.shape[:3] + (2 * m,)), ok[..., None]], -1)
        out = np.where(ok[..., None], out, 0.0)
        if out.shape[2] < K:                                                  # explicit padding
            out = np.concatenate([out, np.zeros((W, F, K - out.shape[2], out.shape[-1]))], 2)
        return out, self.frames.copy()


# ----------------------------------------------------------------------------- pipeline


def _components(adj: np.ndarray) -> np.ndarray:
    """Batched connected components of boolean adjacency ``(B, n, n)`` by min-label propagation."""
    B, n, _ = adj.shape
    labels = np.broadcast_to(np.arange(n), (B, n)).copy()
    adj = adj | np.eye(n, dtype=bool)[None]
    for _ in range(n):
        new = np.where(adj, labels[:, None, :], n).min(-1)
        new = np.take_along_axis(new, new, 1)                             # pointer jumping
        if np.array_equal(new, labels):
            break
        labels = new
    return labels


def _masked_median(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Median along the last axis over finite entries where ``mask``; 0 where there are none."""
    keep = mask & np.isfinite(values)
    v = np.sort(np.where(keep, values, np.inf), axis=-1)
    n = keep.sum(-1)
    k = np.clip((n - 1) // 2, 0, values.shape[-1] - 1)
    return np.where(n > 0, np.take_along_axis(v, k[..., None], -1)[..., 0], 0.0)


class VisionPipeline:
    """From tracked points to the summary quantities of the followed robot (batched over ``B``).

    One object per stream of observations: the environment's ``segmented`` mode
    runs one on its sensor, the reference policy runs one on ``features``
    observations. State: the followed robot's last pixel (dead-reckoned by eq. 12
    with the measured own motion and its last G d while it is lost) and the last
    estimates, ``(B, ...)``. Each update searches around that pixel moved over one
    step, within ``gate`` (widening while lost).

    :meth:`update` takes ``points (B, K, 2 + 2m + 1)`` (layout of
    :class:`FeatureSensor`), ``frames (B,)`` valid flow frames, and the
    association ``cue (B, 2)`` with ``cue_valid (B,)`` (given at reset only), and
    returns a dict of ``pixel, flow, own_motion, leader_term (B, 2)`` and
    ``valid (B,)``, never NaN (held values while invalid).
    """

    def __init__(self, z_ground: float, dt: float, config: SensorConfig, batch: int = 1, rng=None):
        self.z_ground, self.dt, self.config = float(z_ground), float(dt), config
        self.m = config.window
        self.rng = np.random.default_rng(rng)
        self.resize(batch)

    def resize(self, batch: int) -> None:
        self.batch = int(batch)
        self.pred = np.zeros((batch, 2))
        self.flow = np.zeros((batch, 2))
        self.own = np.zeros((batch, 2))
        self.gd = np.zeros((batch, 2))
        self.lost = np.zeros(batch, dtype=np.int64)                # steps since the robot was last found

    def update(self, points, frames, cue, cue_valid) -> dict[str, np.ndarray]:
        cfg, m, dt, zg = self.config, self.m, self.dt, self.z_ground
        pts = np.asarray(points, dtype=np.float64)
        B, K, _ = pts.shape
        if B != self.batch:
            self.resize(B)
        cue_valid = np.asarray(cue_valid, dtype=bool).reshape(B)
        frames = np.asarray(frames).reshape(B).astype(np.int64)
        self.pred = np.where(cue_valid[:, None], np.asarray(cue, dtype=np.float64).reshape(B, 2), self.pred)
        self.flow = np.where(cue_valid[:, None], 0.0, self.flow)
        self.lost = np.where(cue_valid, 0, self.lost)
        p = pts[..., 0:2]
        fl = pts[..., 2:2 + 2 * m].reshape(B, K, m, 2)
        ok = pts[..., -1] > 0.5
        fmask = np.arange(m)[None, :] >= (m - frames)[:, None]               # (B, m)
        # pixels in each frame from the current one and the flows, midpoints for H (eq. 12)
        later = np.flip(np.cumsum(np.flip(fl, 2), 2), 2)                     # sum of flows j..m-1
        mid = p[:, :, None] - dt * later + 0.5 * dt * fl
        inlier, u, tau2 = static_ground_consensus(mid, fl, zg, mask=ok, frame_mask=fmask, rng=self.rng,
                                                  n_hypotheses=cfg.n_hypotheses)
        moving = ok & ~inlier & (frames > 0)[:, None]
        fresh = frames == 0
        # where the robot should be now: its last pixel moved over one step by eq. (12), with this
        # step's measured own motion (the static consensus, newest frame) and its last G d
        H_last, _ = interaction_matrices(self.pred, zg)
        u_now = np.nan_to_num(u[:, -1])
        pred = self.pred + dt * (np.einsum("bij,bj->bi", H_last, u_now) + self.gd)
        pred = np.where((fresh | cue_valid)[:, None], self.pred, pred)

        # group the unexplained points by proximity; adaptive link: 2.5 x median 3rd-NN distance
        dx, dy = p[:, :, None, 0] - p[:, None, :, 0], p[:, :, None, 1] - p[:, None, :, 1]
        d = np.sqrt(dx * dx + dy * dy)                                        # (B, K, K)
        both = moving[:, :, None] & moving[:, None, :]
        dm = np.where(both & ~np.eye(K, dtype=bool), d, np.inf)
        kth = np.sort(dm, axis=-1)[..., min(2, max(K - 1, 0))]
        link = 2.5 * _masked_median(kth, moving)
        comp = _components(both & (d <= link[:, None, None]))

        # the followed robot: the group of the unexplained point nearest the prediction
        dpred = np.linalg.norm(p - pred[:, None], axis=-1)
        dmov = np.where(moving, dpred, np.inf)
        j = np.argmin(dmov, axis=1)
        gate = cfg.gate * np.minimum(1.0 + 0.1 * self.lost, 4.0)
        near = dmov[np.arange(B), j] < gate
        # a robot is compact: its group stays within the gate of the point that was found
        dj = d[np.arange(B), j]                                               # (B, K)
        group = moving & (comp == comp[np.arange(B), j][:, None]) & near[:, None] & (dj < cfg.gate)
        # rigid planar motion per frame must explain the group (flow = G(p) theta_j): drops mismatches
        _, G = interaction_matrices(mid, zg)
        G = G * (group[:, :, None] & fmask[:, None, :])[..., None, None]
        A = (G[..., :, None] * G[..., None, :]).sum((1, 3))                  # (B, m, 3, 3)
        A = A + (1e-12 * np.trace(A, axis1=-2, axis2=-1) + 1e-300)[..., None, None] * np.eye(3)
        rhs = (G * np.where(group[..., None, None], fl, 0.0)[..., None]).sum((1, 3))
        theta = np.linalg.solve(A, rhs[..., None])[..., 0]
        _, G = interaction_matrices(mid, zg)
        res = ((fl - (G * theta[:, None, :, None, :]).sum(-1)) ** 2 * fmask[:, None, :, None]).sum((-1, -2))
        group &= res < 4.0 * tau2[:, None]
        # no flow yet (right after reset): the points around the given association
        group = np.where(fresh[:, None], ok & (dpred < gate[:, None]), group)
        size = group.sum(1)
        valid = size >= cfg.min_group_size
        given = fresh & cue_valid & ~valid                 # the association itself, at reset
        valid |= given

        w = group.astype(np.float64)
        n_ = np.maximum(size, 1)[:, None]
        pixel = np.where(given[:, None], pred, np.einsum("bk,bkc->bc", w, p) / n_)
        flow = np.einsum("bk,bkc->bc", w, fl[:, :, -1]) / n_
        own = ego_motion(mid[:, :, -1], fl[:, :, -1], zg, weights=(inlier & ok & ~group))
        own_ok = np.all(np.isfinite(own), -1) & ~fresh
        own = np.where(own_ok[:, None], own, np.where(fresh[:, None], 0.0, self.own))
        H, _ = interaction_matrices(pixel, zg)
        gd = flow - np.einsum("bij,bj->bi", H, own)                           # eq. (15)
        valid &= fresh | own_ok

        self.own = own
        # found: its measured pixel; lost: the prediction (dead reckoning) and a wider search
        self.pred = np.where(valid[:, None], pixel, pred)
        self.lost = np.where(valid, 0, self.lost + 1)
        self.flow = np.where(valid[:, None], flow, self.flow)
        self.gd = np.where(valid[:, None], gd, self.gd)
        out_pixel = self.pred
        clean = lambda a: np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0)   # noqa: E731
        return {"pixel": clean(out_pixel), "flow": clean(self.flow), "own_motion": clean(own),
                "leader_term": clean(self.gd), "valid": valid}
