"""Observation modes: what each follower's camera gives it, as a fixed-size float32 vector.

A mode is a class registered in :data:`OBSERVATION_MODES`. It is built on a
:class:`~omniform_env.sim.world.FormationWorld` and the scenario's ``sensor`` block,
and the environment calls ``reset`` after every world reset and ``observe``
after every reset and step. ``observe`` returns ``(num_worlds, num_followers, D)``.

The *summary* layout (:data:`~omniform_env.env.layouts.SUMMARY_LAYOUT`, below) is shared by the ``oracle`` mode (a perfect camera)
and by modes that estimate the same quantities from noisy image measurements,
so a policy written against it runs on either.

{summary_table}
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from ..geometry.camera import image_velocity_terms
from ..numerics import reshape_view
from ..perception.tracker import VisionPipeline
from ..sim.world import FormationWorld
from ..vision.config import SensorConfig
from ..vision.noise import hash_keys
from ..vision.sensor import FeatureSensor
from .layouts import (
    HEADER_FIELDS,
    HEADER_LAYOUT,
    HEADER_SIZE,
    POINT_LAYOUT,
    SUMMARY_LAYOUT,
    SUMMARY_SIZE,
    features_size,
    layout_table,
    summary_vector,
)

__doc__ = __doc__.replace("{summary_table}", layout_table(SUMMARY_LAYOUT, indent=""))

__all__ = [
    "ObservationModel",
    "OracleObservation",
    "FeaturesObservation",
    "SegmentedObservation",
    "OBSERVATION_MODES",
    "make_observation_model",
]

class ObservationModel:
    """Base class of an observation mode (see the module docstring).

    Subclasses set ``name`` and implement ``observation_size`` and ``observe``;
    the ``sensor`` block they get is already validated (:class:`~omniform_env.vision.config.SensorConfig`).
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
        u_f = w.follower_inputs()
        hu, gd = image_velocity_terms(p, w.z_ground, u_f, w.external_input())
        r = np.sqrt(p[..., 0] ** 2 + p[..., 1] ** 2)
        sc = w.scenario
        valid = (r >= sc.r_min) & (r < sc.r_max)
        return summary_vector(p, hu + gd, u_f, w.desired, gd, valid, u_f)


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

    per_world_rngs = True          # FormationBatch passes one generator per world: see FeatureSensor.reset

    def reset(self, rng, mask: np.ndarray | None = None) -> None:
        self.tracker.reset(rng, mask)
        n_worlds = self.world.num_worlds
        self._cue = np.zeros((n_worlds, self.world.num_followers), dtype=bool)
        self._cue[np.arange(n_worlds) if mask is None else np.flatnonzero(mask)] = True


class FeaturesObservation(_VisionObservation):
    """Raw measurements: K tracked points per follower, no label, plus a small header.

    Layout (D = 8 + K (2m + 3)); K = ``sensor.max_features``, m = ``sensor.window``:
    the header

{header_table}

    then K points of 2m + 3 numbers each (point i starts at 8 + i (2m + 3)):

{point_table}

    Point order is shuffled every step: it carries no label. The cue is the
    association given at reset (the robot to follow); afterwards a policy keeps
    it by tracking (:class:`~omniform_env.perception.tracker.VisionPipeline`).
    """

    __doc__ = (__doc__.replace("{header_table}", layout_table(HEADER_LAYOUT))
               .replace("{point_table}", layout_table(POINT_LAYOUT)))
    name = "features"

    @property
    def observation_size(self) -> int:
        return features_size(self.config)

    def observe(self) -> np.ndarray:
        w = self.world
        n_worlds, n_followers = w.num_worlds, w.num_followers
        obs = np.empty((n_worlds, n_followers, self.observation_size), np.float32)
        # the sensor writes its points straight into the observation (float64 values rounded once, as astype)
        points = reshape_view(obs[..., HEADER_SIZE:], (n_worlds, n_followers, self.config.max_features, -1))
        _, frames = self.tracker.measure(out=points)
        header = np.zeros((n_worlds, n_followers, HEADER_SIZE))
        header[..., HEADER_FIELDS["desired"]] = w.desired
        header[..., HEADER_FIELDS["last_command"]] = w.follower_inputs()
        if self._cue.any():                                     # the association, given at reset only
            header[..., HEADER_FIELDS["cue"]] = np.where(self._cue[..., None], w.followed_pixel(), 0.0)
        header[..., HEADER_FIELDS["cue_valid"]] = self._cue[..., None]
        header[..., HEADER_FIELDS["frames"]] = frames[:, None, None]
        self._cue[:] = False
        obs[..., :HEADER_SIZE] = header
        return obs


class SegmentedObservation(_VisionObservation):
    """The perception pipeline's estimates in the summary layout (module docstring).

    The same sensor as ``features`` feeds :class:`~omniform_env.perception.tracker.VisionPipeline`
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
        m = self.config.window
        self._points_shape = (world.num_worlds, world.num_followers, self.config.max_features, 2 + 2 * m + 1)

    @property
    def observation_size(self) -> int:
        return SUMMARY_SIZE

    def reset(self, rng, mask: np.ndarray | None = None) -> None:
        super().reset(rng, mask)
        # each camera's hypotheses keyed by its world's sensor key and its follower index: a world's
        # estimates do not depend on the batch it is in
        w = self.world
        idx = np.arange(w.num_worlds) if mask is None else np.flatnonzero(mask)
        rows = (idx[:, None] * w.num_followers + np.arange(w.num_followers)[None]).ravel()
        self.pipeline.seed_rows(rows, hash_keys(self.tracker.key[idx][:, None], np.arange(w.num_followers)[None]).ravel())

    def observe(self) -> np.ndarray:
        w = self.world
        n_worlds, n_followers = w.num_worlds, w.num_followers
        # float32 straight from the sensor when the pipeline works in float32 (it would cast its input)
        points = np.empty(self._points_shape, self.pipeline.dtype)
        pts, frames = self.tracker.measure(out=points)
        # the association is given at reset only (never read from the world state afterwards)
        cue = (np.where(self._cue[..., None], w.followed_pixel(), 0.0) if self._cue.any()
               else np.zeros((n_worlds, n_followers, 2)))
        cameras = n_worlds * n_followers
        est = self.pipeline.update(pts.reshape(cameras, *pts.shape[2:]), np.repeat(frames, n_followers),
                                   cue.reshape(cameras, 2), self._cue.reshape(cameras))
        self._cue[:] = False
        shape = (n_worlds, n_followers, 2)
        return summary_vector(est["pixel"].reshape(shape), est["flow"].reshape(shape),
                              est["own_motion"].reshape(shape), w.desired, est["leader_term"].reshape(shape),
                              est["valid"].reshape(n_worlds, n_followers), w.follower_inputs())


OBSERVATION_MODES["features"] = FeaturesObservation
OBSERVATION_MODES["segmented"] = SegmentedObservation
