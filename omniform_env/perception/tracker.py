"""The perception pipeline: from one camera's tracked points to the followed robot's summary quantities.

:class:`VisionPipeline` runs, batched over cameras, the static-ground consensus
(eq. 14, :func:`~omniform_env.perception.estimators.static_ground_consensus`),
finds the followed robot's group (the points the consensus does not explain,
grouped by image proximity, the group nearest the robot's predicted pixel,
checked by a rigid-motion fit) and returns its pixel, flow, G d (eq. 15) and a
validity flag. The association is given once at reset (the followed robot's
pixel) and kept by tracking; the world state is never read.
"""

from __future__ import annotations

import numpy as np

from ..geometry.camera import interaction_matrices
from ..vision.config import SensorConfig
from ..numerics import connected_components, masked_quantile
from .estimators import ego_motion, rigid_motion_frames, static_ground_consensus
from .segmentation import LINK_FACTOR, LINK_NEIGHBOUR

__all__ = ["VisionPipeline", "track_geometry", "GATE_WIDENING", "GATE_CAP", "RIGID_RESIDUAL_FACTOR"]

GATE_WIDENING = 0.1
"""The search gate grows by this fraction of ``sensor.gate`` per step the robot stays lost ..."""
GATE_CAP = 4.0
"""... up to this multiple of ``sensor.gate``."""
RIGID_RESIDUAL_FACTOR = 4.0
"""A group point is dropped when its rigid-fit residual exceeds this multiple of the consensus threshold tau^2."""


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
        pts = np.asarray(points, dtype=np.float64)
        B = pts.shape[0]
        if B != self.batch:
            self.resize(B)
        frames = np.asarray(frames).reshape(B).astype(np.int64)
        cue_valid = self._take_cue(cue, cue_valid)
        p, fl, ok, fmask, mid = track_geometry(pts, frames, self.m, self.dt)
        inlier, u, tau2 = static_ground_consensus(mid, fl, self.z_ground, mask=ok, frame_mask=fmask, rng=self.rng,
                                                  n_hypotheses=self.config.n_hypotheses)
        fresh = frames == 0
        moving = ok & ~inlier & ~fresh[:, None]
        pred = self._predict(u, fresh | cue_valid)
        gate = self.config.gate * np.minimum(1.0 + GATE_WIDENING * self.lost, GATE_CAP)
        dpred = np.linalg.norm(p - pred[:, None], axis=-1)
        group = self._proximity_group(p, moving, dpred, gate)
        group = self._rigid_check(group, mid, fl, fmask, tau2)
        # no flow yet (right after reset): the points around the given association
        group = np.where(fresh[:, None], ok & (dpred < gate[:, None]), group)
        return self._estimates(group, inlier & ok, p, fl, mid, pred, fresh, cue_valid)

    def _take_cue(self, cue, cue_valid) -> np.ndarray:
        """Where the association is given (reset), it replaces the tracked pixel and clears the state."""
        B = self.batch
        cue_valid = np.asarray(cue_valid, dtype=bool).reshape(B)
        self.pred = np.where(cue_valid[:, None], np.asarray(cue, dtype=np.float64).reshape(B, 2), self.pred)
        self.flow = np.where(cue_valid[:, None], 0.0, self.flow)
        self.lost = np.where(cue_valid, 0, self.lost)
        return cue_valid

    def _predict(self, u, hold) -> np.ndarray:
        """Where the robot should be now: its last pixel moved over one step by eq. (12).

        Uses this step's measured own motion (the static consensus, newest frame)
        and the robot's last G d; ``hold`` (B,) keeps the last pixel (no flow yet, or a new cue).
        """
        H_last, _ = interaction_matrices(self.pred, self.z_ground)
        u_now = np.nan_to_num(u[:, -1])
        pred = self.pred + self.dt * (np.einsum("bij,bj->bi", H_last, u_now) + self.gd)
        return np.where(hold[:, None], self.pred, pred)

    def _proximity_group(self, p, moving, dpred, gate) -> np.ndarray:
        """The followed robot: the proximity group of the unexplained point nearest the prediction.

        The unexplained points are linked within :data:`LINK_FACTOR` times the median distance
        to their :data:`LINK_NEIGHBOUR`-th nearest unexplained point; the group of the one
        nearest the prediction, if it lies within ``gate``, kept within the sensor's gate of it.
        """
        B, K = moving.shape
        dx, dy = p[:, :, None, 0] - p[:, None, :, 0], p[:, :, None, 1] - p[:, None, :, 1]
        d = np.sqrt(dx * dx + dy * dy)                                        # (B, K, K)
        both = moving[:, :, None] & moving[:, None, :]
        dm = np.where(both & ~np.eye(K, dtype=bool), d, np.inf)
        kth = np.sort(dm, axis=-1)[..., min(LINK_NEIGHBOUR - 1, max(K - 1, 0))]
        link = LINK_FACTOR * masked_quantile(kth, moving, 0.5, empty=0.0)
        comp = connected_components(both & (d <= link[:, None, None]))
        dmov = np.where(moving, dpred, np.inf)
        j = np.argmin(dmov, axis=1)
        near = dmov[np.arange(B), j] < gate
        # a robot is compact: its group stays within the gate of the point that was found
        dj = d[np.arange(B), j]                                               # (B, K)
        return moving & (comp == comp[np.arange(B), j][:, None]) & near[:, None] & (dj < self.config.gate)

    def _rigid_check(self, group, mid, fl, fmask, tau2) -> np.ndarray:
        """Drop the group's points that one rigid planar motion per frame does not explain (flow = G(p) theta_j)."""
        _, G = interaction_matrices(mid, self.z_ground)
        theta = rigid_motion_frames(G, np.where(group[..., None, None], fl, 0.0), group)
        res = ((fl - (G * theta[:, None, :, None, :]).sum(-1)) ** 2 * fmask[:, None, :, None]).sum((-1, -2))
        return group & (res < RIGID_RESIDUAL_FACTOR * tau2[:, None])

    def _estimates(self, group, static, p, fl, mid, pred, fresh, cue_valid) -> dict[str, np.ndarray]:
        """Pixel and flow of the group, own motion (eq. 14 on the static points but the group), G d (eq. 15)."""
        zg = self.z_ground
        size = group.sum(1)
        valid = size >= self.config.min_group_size
        given = fresh & cue_valid & ~valid                 # the association itself, at reset
        valid |= given

        w = group.astype(np.float64)
        n_ = np.maximum(size, 1)[:, None]
        pixel = np.where(given[:, None], pred, np.einsum("bk,bkc->bc", w, p) / n_)
        flow = np.einsum("bk,bkc->bc", w, fl[:, :, -1]) / n_
        own = ego_motion(mid[:, :, -1], fl[:, :, -1], zg, weights=(static & ~group))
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
        return {"pixel": _finite(self.pred), "flow": _finite(self.flow), "own_motion": _finite(own),
                "leader_term": _finite(self.gd), "valid": valid}


def track_geometry(pts, frames, m, dt):
    """Split the sensor's points ``(B, K, 2 + 2m + 1)`` and place every frame.

    Returns ``p (B, K, 2)`` current pixels, ``fl (B, K, m, 2)`` flows (oldest
    first), ``ok (B, K)`` valid points, ``fmask (B, m)`` valid frames and
    ``mid (B, K, m, 2)``: each frame's midpoint pixel (current pixel minus the
    later flows times dt, eq. 12's H and G are taken there).
    """
    B, K, _ = pts.shape
    p = pts[..., 0:2]
    fl = pts[..., 2:2 + 2 * m].reshape(B, K, m, 2)
    ok = pts[..., -1] > 0.5
    fmask = np.arange(m)[None, :] >= (m - frames)[:, None]                   # (B, m)
    later = np.flip(np.cumsum(np.flip(fl, 2), 2), 2)                         # sum of flows j..m-1
    mid = p[:, :, None] - dt * later + 0.5 * dt * fl
    return p, fl, ok, fmask, mid


def _finite(a: np.ndarray) -> np.ndarray:
    return np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0)
