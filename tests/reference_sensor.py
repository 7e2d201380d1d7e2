"""A slow reference of :class:`omniform_env.vision.sensor.FeatureSensor`: the first implementation, kept for
cross-checks.

It recomputes every frame of the track window on every step with
``(W, F, S, P, N)`` temporaries (S = m + 1 frames, P points, N robots), which
makes it easy to read and slow. ``tests/test_sensor.py`` checks that the
production sensor, which measures each frame once, returns the same output
for the same seed.

Two changes from the first implementation, made in the production sensor at
the same time: every random quantity draws from its own stream
(:data:`~omniform_env.vision.noise.SENSOR_STREAMS`; the first version's
channels overlapped, a drop-out draw being the x-noise's second uniform), and
flow noise is added only to flows whose two frames are both in the track
(the first version also put it on the flow just before the window).
"""

from __future__ import annotations

import math

import numpy as np

from omniform_env.geometry.camera import image_radius_to_ground_distance, project
from omniform_env.geometry.kinematics import relative_position
from omniform_env.vision.config import SensorConfig
from omniform_env.vision.noise import SENSOR_STREAMS, hash_keys, normal_pair, uniform, uniform_pair
from omniform_env.vision.scene import sunflower


def _word(h, name):
    return SENSOR_STREAMS.word(h, name)


class ReferenceSensor:
    """The sensor as first written: every window frame recomputed on every step (slow, for cross-checks).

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
        self.offsets = offsets[np.linalg.norm(offsets, axis=1) * self.cell <= reach + math.sqrt(2.0) * self.cell]
        self.body = sunflower(cfg.robot_points, 0.9 * sc.robot_radius)
        R = cfg.robot_points
        self.robot_of_point = np.repeat(np.arange(N), R)                     # (N R,)
        self.robot_ids = (np.uint64(1) << np.uint64(62)) + np.arange(N * R, dtype=np.uint64)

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
        cell_hash = hash_keys(key, cells[..., 0], cells[..., 1])
        floor_xy = (cells + np.stack(uniform_pair(_word(cell_hash, "floor_jitter")), -1)) * self.cell
        Pf = floor_xy.shape[2]

        # robot footprint points in the world at every slot: (W, S, N R, 2)
        pose = self.history[:, :, self.robot_of_point]                      # (W, S, NR, 3)
        c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
        bx, by = np.tile(self.body[:, 0], N), np.tile(self.body[:, 1], N)
        robot_xy = np.stack([pose[..., 0] + c * bx - s * by, pose[..., 1] + s * bx + c * by], -1)

        # everything in each camera's frame at each slot: (W, F, S, P, 2)
        cam = np.swapaxes(cams, 1, 2)[:, :, :, None, :]                       # (W, F, S, 1, 3)
        q_floor = relative_position(cam, floor_xy[:, :, None, :, :])
        q_robot = relative_position(cam, robot_xy[:, None])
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
        centres = relative_position(cam, self.history[:, None, :, :, :2])           # (W, F, S, N, 2)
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
        h = hash_keys(key[..., None], fidx[..., None], ids[:, :, None, :], step)  # (W, F, S, P)
        seen &= uniform(_word(h, "dropout")) >= cfg.dropout
        first = S - 1 - self.frames                                           # first valid slot (W,)
        in_window = np.arange(S)[None, :] >= first[:, None]                   # (W, S)
        tracked = np.all(seen | ~in_window[:, None, :, None], axis=2)         # (W, F, P)

        px = cfg.pixel
        noise = np.stack(normal_pair(_word(h, "pixel_noise")), -1) * (cfg.pixel_noise_px * px)
        bad = (uniform(_word(h, "outlier")) < cfg.outlier_fraction)[..., None]
        mismatch = np.stack(normal_pair(_word(h, "outlier_error")), -1) * (cfg.outlier_px * px)
        meas = pix + noise + np.where(bad, mismatch, 0.0)
        if cfg.quantization_px > 0:
            qstep = cfg.quantization_px * px
            meas = np.round(meas / qstep) * qstep
        flows = (meas[:, :, 1:] - meas[:, :, :-1]) / sc.dt                  # (W, F, m, P, 2)
        if cfg.flow_noise > 0:
            flows = flows + cfg.flow_noise * np.stack(normal_pair(_word(h[:, :, 1:], "flow_noise")), -1)
        frame_ok = in_window[:, :-1]                                          # (W, m): both frames in the window
        flows = np.where(frame_ok[:, None, :, None, None], flows, 0.0)

        self.last_tracked = tracked                                           # before the K budget
        # keep K points by a per-feature priority (no preference for robots), shuffle every step
        K = cfg.max_features
        base_h = hash_keys(key, fidx, ids)
        priority = np.where(tracked, uniform(_word(base_h, "priority")), 2.0)
        if P > K:
            chosen = np.argpartition(priority, K - 1, axis=-1)[..., :K]
        else:
            chosen = np.broadcast_to(np.arange(P), (W, F, P))
        order_key = uniform(_word(hash_keys(key, fidx, ids, self.last_step[:, None, None]), "order"))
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
