"""Observation modes: what each follower's camera gives it, as a fixed-size float32 vector.

A mode is a class registered in :data:`OBSERVATION_MODES`. It is built on a
:class:`~omniform_env.world.FormationWorld` and the scenario's ``sensor`` block,
and the environment calls ``reset`` after every world reset and ``observe``
after every reset and step. ``observe`` returns ``(num_worlds, num_followers, D)``.

The *summary* layout below is shared by the ``oracle`` mode (a perfect camera)
and by modes that estimate the same quantities from noisy image measurements,
so a policy written against it runs on either.

=====  ==========================================================  ==============
index  quantity                                                     units
=====  ==========================================================  ==============
0, 1   (x, y) image position of the followed robot, eq. (1)         image coords
2, 3   its optical flow (x', y')                                    image / s
4, 5   own motion estimate (v_f, omega_f), eq. (14)                 m/s, rad/s
6, 7   desired image position (x_d, y_d)                            image coords
8, 9   image error (x - x_d, y - y_d)                               image coords
10, 11 G d, the followed robot's term of eq. (12), eq. (15)         image / s
12     valid: 1 when the followed robot is measured, else 0         -
13, 14 last command sent (v_f, omega_f)                             m/s, rad/s
=====  ==========================================================  ==============
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .camera import interaction_matrices
from .vision import (HEADER_FIELDS, HEADER_SIZE, FeatureSensor, SensorConfig,
                     VisionPipeline, features_layout)
from .world import FormationWorld

__all__ = [
    "SUMMARY_FIELDS",
    "SUMMARY_SIZE",
    "ObservationModel",
    "OracleObservation",
    "FeaturesObservation",
    "SegmentedObservation",
    "OBSERVATION_MODES",
    "make_observation_model",
    "summary_vector",
]

SUMMARY_FIELDS = {
    "pixel": slice(0, 2),
    "flow": slice(2, 4),
    "own_motion": slice(4, 6),
    "desired": slice(6, 8),
    "error": slice(8, 10),
    "leader_term": slice(10, 12),
    "valid": slice(12, 13),
    "last_command": slice(13, 15),
}
SUMMARY_SIZE = 15


def summary_vector(pixel, flow, own_motion, desired, leader_term, valid, last_command) -> np.ndarray:
    """Assemble the summary layout ``(..., 15)`` float32 from its parts (each ``(..., k)``)."""
    pixel = np.asarray(pixel)
    desired = np.broadcast_to(desired, pixel.shape)
    parts = [pixel, flow, own_motion, desired, pixel - desired, leader_term,
             np.asarray(valid, dtype=np.float64)[..., None], last_command]
    return np.concatenate([np.broadcast_to(p, pixel.shape[:-1] + np.shape(p)[-1:]) for p in parts],
                          axis=-1).astype(np.float32)


class ObservationModel:
    """Base class of an observation mode (see the module docstring).

    Subclasses set ``name`` and implement ``observation_size`` and ``observe``;
    the ``sensor`` block they get is already validated (:class:`~omniform_env.vision.SensorConfig`).
    """

    name: str = ""
    summary_layout: bool = False  # True when observe() returns the summary layout above

    def __init__(self, world: FormationWorld, sensor: dict | None = None):
        self.world = world
        self.sensor = dict(sensor or {})

    @property
    def observation_size(self) -> int:
        raise NotImplementedError

    def space(self) -> spaces.Box:
        """The per-follower observation space (identical for every follower)."""
        return spaces.Box(-np.inf, np.inf, (self.observation_size,), np.float32)

    def reset(self, rng: np.random.Generator, mask: np.ndarray | None = None) -> None:
        """Called after the worlds in ``mask`` were reset (all when None)."""

    def observe(self) -> np.ndarray:
        raise NotImplementedError


class OracleObservation(ObservationModel):
    """A perfect camera: exact image quantities of the followed robot (summary layout).

    The flow is the exact image velocity at the current instant under the
    velocities held over the last step (eq. 12); the own-motion estimate is what
    eq. (14) returns on exact static-ground flows, i.e. the last applied (v_f, omega_f);
    G d is eq. (15) on those exact flows. ``valid`` is 1 while the followed robot
    is inside the sensor's annulus r_min <= r < r_max.
    """

    name = "oracle"
    summary_layout = True

    @property
    def observation_size(self) -> int:
        return SUMMARY_SIZE

    def observe(self) -> np.ndarray:
        w = self.world
        p = w.followed_pixel()
        H, G = interaction_matrices(p, w.z_ground)
        u_f = w.follower_inputs()
        gd = (G @ w.external_input()[..., None])[..., 0]
        flow = (H @ u_f[..., None])[..., 0] + gd
        r = np.linalg.norm(p, axis=-1)
        sc = w.scenario
        valid = (r >= sc.r_min) & (r < sc.r_max)
        return summary_vector(p, flow, u_f, w.desired, gd, valid, u_f)


OBSERVATION_MODES: dict[str, type[ObservationModel]] = {
    "oracle": OracleObservation,
}


def make_observation_model(mode: str, world: FormationWorld, sensor: dict | None = None) -> ObservationModel:
    """Build the observation mode ``mode``; unknown modes and bad sensor keys or values raise ``ValueError``.

    The ``sensor`` block is validated whatever the mode, so a typo in it is caught
    even where the oracle mode would not read it.
    """
    if mode not in OBSERVATION_MODES:
        raise ValueError(f"unknown obs_mode {mode!r} (available: {', '.join(OBSERVATION_MODES)})")
    SensorConfig.from_dict(sensor or {})
    return OBSERVATION_MODES[mode](world, sensor)


# ----------------------------------------------------------------------------- vision modes


class _VisionObservation(ObservationModel):
    """Shared set-up of the modes built on the simulated feature tracker (:mod:`omniform_env.vision`)."""


    def __init__(self, world: FormationWorld, sensor: dict | None = None):
        super().__init__(world, sensor)
        self.config = SensorConfig.from_dict(self.sensor)
        self.tracker = FeatureSensor(world, self.config)

    def reset(self, rng: np.random.Generator, mask: np.ndarray | None = None) -> None:
        self.rng = rng
        self.tracker.reset(rng, mask)
        W = self.world.num_worlds
        self._cue = np.zeros((W, self.world.num_followers), dtype=bool)
        self._cue[np.arange(W) if mask is None else np.flatnonzero(mask)] = True


class FeaturesObservation(_VisionObservation):
    """Raw measurements: K tracked points per follower, no label, plus a small header.

    Layout (D = 8 + K (2m + 3)); K = ``sensor.max_features``, m = ``sensor.window``:

    =========  ===================================================  ============
    index      quantity                                              units
    =========  ===================================================  ============
    0, 1       desired image position (x_d, y_d)                     image
    2, 3       last command sent (v_f, omega_f)                      m/s, rad/s
    4, 5       association cue: followed robot's pixel (at reset)    image
    6          1 on the observation right after reset, else 0        -
    7          valid flow frames in the window (0 ... m)             -
    8 + i P    point i: current pixel (x, y), P = 2m + 3             image
    ... + 2    its m flows (x', y'), oldest first, 0 if not yet      image / s
    ... + 2m+2 1 for a tracked point, 0 for padding (all zeros)      -
    =========  ===================================================  ============

    Point order is shuffled every step: it carries no label. The cue is the
    association given at reset (the robot to follow); afterwards a policy keeps
    it by tracking (:class:`omniform_env.vision.VisionPipeline`).
    """

    name = "features"

    @property
    def observation_size(self) -> int:
        K, per = features_layout(self.config)
        return HEADER_SIZE + K * per

    def observe(self) -> np.ndarray:
        w = self.world
        pts, frames = self.tracker.measure()
        W, F = w.num_worlds, w.num_followers
        header = np.zeros((W, F, HEADER_SIZE))
        header[..., HEADER_FIELDS["desired"]] = w.desired
        header[..., HEADER_FIELDS["last_command"]] = w.follower_inputs()
        if self._cue.any():                                     # the association, given at reset only
            header[..., HEADER_FIELDS["cue"]] = np.where(self._cue[..., None], w.followed_pixel(), 0.0)
        header[..., HEADER_FIELDS["cue_valid"]] = self._cue[..., None]
        header[..., HEADER_FIELDS["frames"]] = frames[:, None, None]
        self._cue[:] = False
        return np.concatenate([header, pts.reshape(W, F, -1)], -1).astype(np.float32)


class SegmentedObservation(_VisionObservation):
    """The perception pipeline's estimates in the summary layout (module docstring).

    The same sensor as ``features`` feeds :class:`omniform_env.vision.VisionPipeline`
    (static-ground consensus, eq. 14; the followed robot's group, kept by
    tracking from the association given at reset; eq. 15). ``valid`` drops when
    the pipeline has lost the followed robot (out of view, occluded, too few
    points); the other fields then hold their last values. Never NaN.
    """

    name = "segmented"
    summary_layout = True

    def __init__(self, world: FormationWorld, sensor: dict | None = None):
        super().__init__(world, sensor)
        sc = world.scenario
        self.pipeline = VisionPipeline(sc.z_ground, sc.dt, self.config,
                                       batch=world.num_worlds * world.num_followers)

    @property
    def observation_size(self) -> int:
        return SUMMARY_SIZE

    def reset(self, rng: np.random.Generator, mask: np.ndarray | None = None) -> None:
        super().reset(rng, mask)
        self.pipeline.rng = rng

    def observe(self) -> np.ndarray:
        w = self.world
        W, F = w.num_worlds, w.num_followers
        pts, frames = self.tracker.measure()
        # the association is given at reset only (never read from the world state afterwards)
        cue = np.where(self._cue[..., None], w.followed_pixel(), 0.0) if self._cue.any() else np.zeros((W, F, 2))
        est = self.pipeline.update(pts.reshape(W * F, *pts.shape[2:]), np.repeat(frames, F),
                                   cue.reshape(W * F, 2), self._cue.reshape(W * F))
        self._cue[:] = False
        shape = (W, F, 2)
        return summary_vector(est["pixel"].reshape(shape), est["flow"].reshape(shape),
                              est["own_motion"].reshape(shape), w.desired, est["leader_term"].reshape(shape),
                              est["valid"].reshape(W, F), w.follower_inputs())


OBSERVATION_MODES["features"] = FeaturesObservation
OBSERVATION_MODES["segmented"] = SegmentedObservation
