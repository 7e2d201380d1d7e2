"""Observation modes: what each follower's camera gives it, as a fixed-size float32 vector (or an image).

A mode is a class registered in :data:`OBSERVATION_MODES`. It is built on a
:class:`~omniform_env.sim.world.FormationWorld` and the scenario's ``sensor`` block,
and the environment calls ``reset`` after every world reset and ``observe``
after every reset and step. ``observe`` returns ``(num_worlds, num_followers, D)``;
the ``image`` mode returns uint8 images ``(num_worlds, num_followers, C, S, S)``, in an
:class:`ObservationDict` with the header when ``sensor.image_header`` is 1.

Modes: ``oracle`` (a perfect camera), ``features`` (the tracked points),
``segmented`` (the pipeline on them), ``image`` (the rendered camera image,
:mod:`omniform_env.vision.render`) and ``image_segmented`` (the pipeline on optical
flow measured in the rendered images, :mod:`omniform_env.perception.flow`).

The *summary* layout (:data:`~omniform_env.env.layouts.SUMMARY_LAYOUT`, below) is shared by the
``oracle`` mode (a perfect camera) and by modes that estimate the same quantities from noisy image measurements,
so a policy written against it runs on either.

{summary_table}
"""

from __future__ import annotations

import copy

import numpy as np
from gymnasium import spaces

from ..geometry.camera import image_velocity_terms, interaction_matrices
from ..perception.flow import PIXEL_ESTIMATES, FollowedPixelFilter, ImageFlowTracker, calibrated_flow_noise
from ..perception.tracker import VisionPipeline
from ..sim.world import FormationWorld
from ..vision.config import SensorConfig
from ..vision.noise import draw_keys, hash_keys
from ..vision.render import ImageRenderer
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
    "ImageObservation",
    "ImageSegmentedObservation",
    "ObservationDict",
    "OBSERVATION_MODES",
    "make_observation_model",
]

_KERNELS = "omniform_env.env.kernels"           # the oracle observation compiled (numba): Backend.kernels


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

    def observe_into(self, out, worlds: np.ndarray) -> None:
        """Bring ``out``, the latest observation (what :meth:`observe` returned last), up to date in place.

        ``worlds`` (sorted indices): the worlds reset since; the others have not changed. By
        default the whole observation is observed again; a mode may compute only theirs.
        """
        new = self.observe()
        if isinstance(new, dict):
            for key, value in new.items():
                out[key][...] = value
        else:
            out[...] = new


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
        if w.backend.compiled:
            kernels, sc = w.backend.kernels(_KERNELS), w.scenario
            out = np.empty(p.shape[:-1] + (SUMMARY_SIZE,), dtype=np.float32)
            kernels.oracle_summary(p, w.inputs, w.follower_index, w.external_input(), w.desired, float(w.z_ground),
                                   float(sc.r_min), float(sc.r_max), kernels.SUMMARY_STARTS, out)
            return out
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

    A point row is a track slot: a track keeps its row while it lives, a new
    track takes a free row drawn at random, and a lost track's row is all zero
    (valid 0) in the step it is lost, then free for a new track. The row index
    carries no label (not floor or robot, not which robot, not age); rows
    holding no track are zero and may lie anywhere among the K
    (:class:`~omniform_env.vision.FeatureSensor`; ``sensor.row_order: shuffled``
    gives instead a new random order every step, valid rows first). The cue is the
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
        obs = np.empty((w.num_worlds, w.num_followers, self.observation_size), np.float32)
        self._write(obs)
        return obs

    def observe_into(self, out, worlds: np.ndarray) -> None:
        """:meth:`ObservationModel.observe_into`: the points of ``worlds`` only, every header."""
        self._write(out, worlds)

    def _write(self, obs: np.ndarray, worlds: np.ndarray | None = None) -> np.ndarray:
        """The observation into ``obs``; ``worlds``: only their points (the others' are already there)."""
        w = self.world
        n_worlds, n_followers = w.num_worlds, w.num_followers
        # the sensor writes its points straight into the observation (float64 values rounded once, as astype)
        _, frames = self.tracker.measure(out=obs, start=HEADER_SIZE, worlds=worlds)
        if w.backend.compiled:                       # the same header in one compiled pass
            kernels = w.backend.kernels(_KERNELS)
            given = np.count_nonzero(self._cue) > 0           # .any(): three times as long on a few flags
            cue = w.followed_pixel() if given else w.desired[None]   # the association, at reset only
            kernels.features_header(w.desired, w.inputs, w.follower_index, cue, self._cue, frames,
                                    kernels.HEADER_STARTS, obs)
            if given:
                self._cue.fill(False)
            return obs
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
                                       batch=world.num_worlds * world.num_followers, backend=world.backend,
                                       compiled=None if self.config.compiled_pipeline else False)
        m = self.config.window
        self._points_shape = (world.num_worlds, world.num_followers, self.config.max_features, 2 + 2 * m + 1)
        # the worlds with a frame the pipeline has not seen (reset, or stepped since the last observe) and the
        # last estimates: an observe after a partial reset updates only the reset worlds' cameras
        self._due = np.ones(world.num_worlds, dtype=bool)
        self._observed_step = np.full(world.num_worlds, -1, dtype=np.int64)
        self._estimates = None

    @property
    def observation_size(self) -> int:
        return SUMMARY_SIZE

    def reset(self, rng, mask: np.ndarray | None = None) -> None:
        super().reset(rng, mask)
        # each camera's hypotheses keyed by its world's sensor key and its follower index: a world's
        # estimates do not depend on the batch it is in
        _seed_pipeline(self.pipeline, self.tracker.key, mask, self.world.num_followers)
        self._due[slice(None) if mask is None else np.asarray(mask, dtype=bool)] = True

    def observe(self) -> np.ndarray:
        w = self.world
        n_worlds, n_followers = w.num_worlds, w.num_followers
        due = self._due | (w.step_count != self._observed_step)
        # the pipeline sees each frame once: the cameras of worlds without a new frame keep their estimates
        # (and their points are not needed)
        some = self._estimates is not None and np.count_nonzero(due) < n_worlds
        worlds = due.nonzero()[0] if some else None
        rows = _cameras(worlds, n_followers) if some else None
        # float32 straight from the sensor when the pipeline works in float32 (it would cast its input)
        points = np.empty(self._points_shape, self.pipeline.dtype)
        pts, frames = self.tracker.measure(out=points, worlds=worlds)
        summary, self._estimates = _pipeline_summary(w, self.pipeline,
                                                     pts.reshape(n_worlds * n_followers, *pts.shape[2:]),
                                                     frames.repeat(n_followers), self._cue, rows=rows,
                                                     previous=self._estimates)
        self._due.fill(False)
        self._observed_step = w.step_count.copy()
        return summary


def _seed_pipeline(pipeline: VisionPipeline, keys: np.ndarray, mask: np.ndarray | None, num_followers: int) -> None:
    """Key each reset camera's random hypotheses by its world's key and its follower index.

    So a world's estimates do not depend on the batch it is in. ``keys (W,)``; ``mask``
    the reset worlds (all when None).
    """
    idx = np.arange(len(keys)) if mask is None else np.flatnonzero(mask)
    F = num_followers
    pipeline.seed_rows(_cameras(idx, F), hash_keys(keys[idx][:, None], np.arange(F)[None]).ravel())


def _cameras(worlds: np.ndarray, num_followers: int) -> np.ndarray:
    """The pipeline rows (cameras, world-major) of ``worlds``: ``(len(worlds) F,)``."""
    return (np.asarray(worlds)[:, None] * num_followers + np.arange(num_followers)).ravel()


def _pipeline_summary(world: FormationWorld, pipeline: VisionPipeline, points: np.ndarray, frames: np.ndarray,
                      cue_flags: np.ndarray, refine=None, rows=None, previous=None) -> tuple[np.ndarray, dict]:
    """The summary layout ``(W, F, 15)`` estimated by ``pipeline`` from ``points (W F, K, D)``, ``frames (W F,)``.

    The association cue (the followed robot's pixel) is given to the cameras flagged
    in ``cue_flags (W, F)`` only, right after their reset, and the flags are then
    cleared: the pipeline never reads the world state afterwards. ``refine``: None, or a
    function of the estimates (and of ``rows``, when given) that returns them with another
    pixel (and G d, eq. 15, at it). ``rows``: update only these cameras (each flagged camera
    among them); the others keep their estimates in ``previous`` (the estimates this returned
    last). Returns the summary and the (refined) estimates.
    """
    W, F = world.num_worlds, world.num_followers
    given = np.count_nonzero(cue_flags) > 0
    cue = np.where(cue_flags[..., None], world.followed_pixel(), 0.0) if given else np.zeros((W, F, 2))
    cue, flags = cue.reshape(W * F, 2), cue_flags.reshape(W * F)
    if rows is None:
        est = pipeline.update(points, frames, cue, flags)
        if refine is not None:
            est = refine(est)
    else:
        est = {key: value.copy() for key, value in previous.items()}
        if len(rows):
            part = pipeline.update(points[rows], frames[rows], cue[rows], flags[rows], rows=rows)
            if refine is not None:
                part = refine(part, rows)
            for key, value in part.items():
                est[key][rows] = value
    if given:
        cue_flags.fill(False)
    if world.backend.compiled:                   # the same layout in one compiled pass
        kernels = world.backend.kernels(_KERNELS)
        summary = np.empty((W, F, SUMMARY_SIZE), dtype=np.float32)
        kernels.estimates_summary(est["pixel"], est["flow"], est["own_motion"], est["leader_term"], est["valid"],
                                  world.desired, world.inputs, world.follower_index, kernels.SUMMARY_STARTS, summary)
        return summary, est
    shape = (W, F, 2)
    summary = summary_vector(est["pixel"].reshape(shape), est["flow"].reshape(shape), est["own_motion"].reshape(shape),
                             world.desired, est["leader_term"].reshape(shape), est["valid"].reshape(W, F),
                             world.follower_inputs())
    return summary, est


OBSERVATION_MODES["features"] = FeaturesObservation
OBSERVATION_MODES["segmented"] = SegmentedObservation


# ----------------------------------------------------------------------------- image modes


class ObservationDict(dict):
    """A dict of batched observation arrays that indexes like one array: ``obs[i]`` is ``{key: value[i]}``.

    The image mode's observations are a gymnasium ``Dict`` (an image and a float
    header cannot share one Box); this container lets the batch's front ends
    take a world's or a follower's observation with ``obs[i]`` as they do for
    array observations. String keys are the dict's own.
    """

    def __getitem__(self, key):
        if isinstance(key, str):
            return dict.__getitem__(self, key)
        return ObservationDict({k: v[key] for k, v in self.items()})

    def copy(self) -> ObservationDict:
        return ObservationDict({k: np.array(v, copy=True) for k, v in self.items()})


class _ImageSource:
    """The renderer of every follower's camera and its reset bookkeeping, shared by the image modes."""

    def __init__(self, world: FormationWorld, config: SensorConfig, size: int, interpolation: str,
                 supersample: int = 1):
        self.world = world
        self.renderer = ImageRenderer(world.scenario, world.follower_index, size, body_height=config.body_height,
                                      interpolation=interpolation, supersample=supersample)
        self.size = size

    def render(self) -> np.ndarray:
        """``(W, F, size, size)`` uint8 of the current poses."""
        return self.renderer.render(self.world.poses)


class ImageObservation(ObservationModel):
    """The follower's camera image: a ``uint8`` image of ``sensor.image_size`` pixels per side, plus the header.

    ``image``: ``(C, S, S)`` uint8, channel-first (SB3's image convention), C =
    ``sensor.image_frames``: channel 0 the current frame and, with 2, channel 1
    the previous one (the current one again right after reset). Pixels as
    :mod:`omniform_env.vision.render` says: column ~ image x (forward to the right),
    row ~ -y, the horizon circle inscribed, dark blind disk and corners.
    ``header``: the features mode's 8 numbers (desired pixel, last command, the
    association cue at reset, cue valid, frames: 0 right after reset, then
    ``image_frames - 1``).

    With ``sensor.image_header = 1`` (default) the space is a gymnasium ``Dict``
    of ``image`` and ``header`` (SB3's ``MultiInputPolicy``); a ``Box`` holds one
    dtype, and the header's floats (image units, m/s) would not survive uint8.
    With 0 it is the image ``Box`` alone (SB3's ``CnnPolicy``). Rendering is
    NumPy only (nearest-texel floor, no extra needed).
    """

    name = "image"

    def __init__(self, world: FormationWorld, sensor: dict | None = None):
        super().__init__(world, sensor)
        self.config = cfg = SensorConfig.from_dict(self.sensor)
        self.source = _ImageSource(world, cfg, cfg.image_size, "nearest")
        self.channels = cfg.image_frames
        self._cur = self._prev = None
        self._reset_rows = None
        self._cue = np.zeros((world.num_worlds, world.num_followers), dtype=bool)
        self._since_reset = np.zeros(world.num_worlds, dtype=np.int64)
        self._last_step = np.full(world.num_worlds, -1, dtype=np.int64)

    @property
    def observation_size(self) -> int:
        return self.channels * self.config.image_size ** 2 + (HEADER_SIZE if self.config.image_header else 0)

    def image_space(self) -> spaces.Box:
        S = self.config.image_size
        return spaces.Box(0, 255, (self.channels, S, S), np.uint8)

    def space(self) -> spaces.Space:
        if not self.config.image_header:
            return self.image_space()
        return spaces.Dict({"image": self.image_space(),
                            "header": spaces.Box(-np.inf, np.inf, (HEADER_SIZE,), np.float32)})

    def reset(self, rng, mask: np.ndarray | None = None) -> None:
        idx = np.arange(self.world.num_worlds) if mask is None else np.flatnonzero(mask)
        self._cue[idx] = True
        self._since_reset[idx] = 0
        self._last_step[idx] = self.world.step_count[idx]
        self._reset_rows = idx

    def observe(self):
        w = self.world
        frame = self.source.render()
        if self._cur is None:
            self._cur, self._prev = frame.copy(), frame.copy()
        stepped = w.step_count != self._last_step
        self._since_reset[stepped] += 1
        self._last_step = w.step_count.copy()
        self._prev[stepped] = self._cur[stepped]        # the worlds that moved: a new frame, the last one previous
        self._cur[stepped] = frame[stepped]
        if self._reset_rows is not None:                # no previous frame yet: the current one again
            self._cur[self._reset_rows] = frame[self._reset_rows]
            self._prev[self._reset_rows] = frame[self._reset_rows]
            self._reset_rows = None
        image = np.empty((w.num_worlds, w.num_followers, self.channels) + frame.shape[2:], np.uint8)
        image[:, :, 0] = self._cur
        if self.channels == 2:
            image[:, :, 1] = self._prev
        if not self.config.image_header:
            self._cue[:] = False
            return image
        header = np.zeros((w.num_worlds, w.num_followers, HEADER_SIZE), np.float32)
        header[..., HEADER_FIELDS["desired"]] = w.desired
        header[..., HEADER_FIELDS["last_command"]] = w.follower_inputs()
        if self._cue.any():
            header[..., HEADER_FIELDS["cue"]] = np.where(self._cue[..., None], w.followed_pixel(), 0.0)
        header[..., HEADER_FIELDS["cue_valid"]] = self._cue[..., None]
        header[..., HEADER_FIELDS["frames"]] = np.minimum(self._since_reset, self.channels - 1)[:, None, None]
        self._cue[:] = False
        return ObservationDict({"image": image, "header": header})


class ImageSegmentedObservation(ObservationModel):
    """The perception pipeline on optical flow measured in rendered images, in the summary layout.

    Each follower's camera renders ``sensor.flow_image_size`` pixels per side
    (bilinear floor, :mod:`omniform_env.vision.render`); an
    :class:`~omniform_env.perception.flow.ImageFlowTracker` follows Shi-Tomasi corners
    with pyramidal Lucas-Kanade (OpenCV) and hands ``sensor.max_features`` tracks
    with their flows over ``sensor.window`` frames, in image units, to the same
    :class:`~omniform_env.perception.tracker.VisionPipeline` as ``segmented``
    (static-ground consensus, eq. 14; the followed robot's group, kept by
    tracking from the association given at reset; eq. 15). The followed robot's
    pixel is then ``sensor.image_pixel_estimate``'s
    (:class:`~omniform_env.perception.flow.FollowedPixelFilter`): 0 the group's
    centroid, as the pipeline gives it (the paper's); 1 propagated by the group's flow
    and pulled to the centroid; 2 (default) pulled to the centre of the robot's
    footprint target measured in the image; G d (eq. 15) is taken at that pixel.
    With ``sensor.image_flow_noise`` 1 (default) the pipeline's consensus is handed the
    tracker's calibrated flow noise
    (:func:`~omniform_env.perception.flow.calibrated_flow_noise`) instead of estimating
    it per step (0); the NumPy pipeline only (with it the pipeline runs NumPy on either backend).
    Fields as the summary layout; never NaN. Needs the ``vision`` extra.
    """

    name = "image_segmented"
    summary_layout = True
    per_world_rngs = True

    def __init__(self, world: FormationWorld, sensor: dict | None = None):
        super().__init__(world, sensor)
        self.config = cfg = SensorConfig.from_dict(self.sensor)
        sc = world.scenario
        self.source = _ImageSource(world, cfg, cfg.flow_image_size, "bilinear", supersample=8)
        cameras = world.num_worlds * world.num_followers
        self.flow = ImageFlowTracker(cfg, cfg.flow_image_size, sc.dt, sc.r_min, sc.r_max, batch=cameras,
                                     z_ground=sc.z_ground)
        noise = calibrated_flow_noise(cfg.flow_image_size, sc.dt) if cfg.image_flow_noise else None
        # the calibrated noise is the NumPy pipeline's alone: with it the pipeline runs NumPy on either backend
        self.pipeline = VisionPipeline(sc.z_ground, sc.dt, cfg, batch=cameras, backend=world.backend,
                                       compiled=None if cfg.compiled_pipeline else False, noise_std=noise)
        self.pixel_filter = FollowedPixelFilter(PIXEL_ESTIMATES[cfg.image_pixel_estimate], cfg.flow_image_size, sc.dt,
                                                batch=cameras)
        self.key = np.zeros(world.num_worlds, dtype=np.uint64)
        self._cue = np.zeros((world.num_worlds, world.num_followers), dtype=bool)
        self._last_step = np.full(world.num_worlds, -1, dtype=np.int64)
        self._due = np.ones(world.num_worlds, dtype=bool)    # reset since the last observe (see SegmentedObservation)
        self._images = None                                   # the frames the newest flows were measured in
        self.last_images = None
        self.last_points = None
        self.last_estimates = None

    @property
    def observation_size(self) -> int:
        return SUMMARY_SIZE

    def reset(self, rng, mask: np.ndarray | None = None) -> None:
        w = self.world
        idx = np.arange(w.num_worlds) if mask is None else np.flatnonzero(mask)
        self.key[idx] = draw_keys(rng, idx)
        _seed_pipeline(self.pipeline, self.key, mask, w.num_followers)
        self._cue[idx] = True
        images = self.source.render()
        self.last_images = images
        restart = np.repeat(np.isin(np.arange(w.num_worlds), idx), w.num_followers)   # the reset worlds' cameras
        self.flow.reset(images.reshape(-1, *images.shape[2:]), restart)
        self.pixel_filter.reset(restart)
        self._images = images.reshape(-1, *images.shape[2:])
        self._last_step[idx] = w.step_count[idx]
        self._due[idx] = True

    def observe(self) -> np.ndarray:
        w = self.world
        n_followers = w.num_followers
        moved = w.step_count != self._last_step
        due = self._due | moved
        if moved.any():
            images = self.source.render()
            self.last_images = images
            # the last command seeds the tracker's search (the follower knows what it sent); flows come from the images
            pts, frames = self.flow.update(images.reshape(-1, *images.shape[2:]), np.repeat(moved, n_followers),
                                           motion=w.follower_inputs().reshape(-1, 2))
            self._images = images.reshape(-1, *images.shape[2:])
            self._last_step = w.step_count.copy()
        else:
            pts, frames = self.flow.points(), self.flow.frames.copy()
        self.last_points = pts
        # the pipeline and the pixel filter see each frame once: after a partial reset, the reset worlds' cameras
        rows = None if self.last_estimates is None or due.all() else _cameras(np.flatnonzero(due), n_followers)
        summary, self.last_estimates = _pipeline_summary(w, self.pipeline, pts.astype(self.pipeline.dtype), frames,
                                                         self._cue, refine=self._refine, rows=rows,
                                                         previous=self.last_estimates)
        self._due[:] = False
        return summary

    def _refine(self, est: dict, rows=None) -> dict:
        """The estimates with :class:`FollowedPixelFilter`'s pixel, and G d (eq. 15) at it (of cameras ``rows``)."""
        if self.pixel_filter.estimate == "centroid":
            return est
        est = dict(est, centroid=est["pixel"])
        every = rows is None
        filt = self.pixel_filter if every else copy.copy(self.pixel_filter)   # the rows' own state, put back below
        images = self._images if every else self._images[rows]
        if not every:
            filt.pixel, filt.ready = self.pixel_filter.pixel[rows], self.pixel_filter.ready[rows]
        est["pixel"] = filt.update(est["pixel"], est["flow"], est["valid"], images)
        # the pipeline's next search is centred on the robot, not on its corners' mean (nor, while lost, on dead
        # reckoning)
        pred = self.pipeline.pred if every else self.pipeline.pred[rows]
        centre = filt.search_centre(pred, est["valid"], images)
        if every:
            self.pipeline.pred = centre
        else:
            self.pipeline.pred[rows] = centre
            for name in ("pixel", "ready", "marker_used"):
                getattr(self.pixel_filter, name)[rows] = getattr(filt, name)
        H, _ = interaction_matrices(est["pixel"], self.world.scenario.z_ground)
        gd = est["flow"] - np.einsum("bij,bj->bi", H, est["own_motion"])
        est["leader_term"] = np.where(est["valid"][:, None], gd, est["leader_term"])
        return est


OBSERVATION_MODES["image"] = ImageObservation
OBSERVATION_MODES["image_segmented"] = ImageSegmentedObservation
