"""The perception pipeline: from one camera's tracked points to the followed robot's summary quantities.

:class:`VisionPipeline` runs, batched over cameras, the static-ground consensus
(eq. 14, :func:`~omniform_env.perception.estimators.static_ground_consensus`),
warm-started from the camera's last estimate, finds the followed robot's group
(the points the consensus does not explain near the robot's predicted pixel,
grouped by image proximity, checked by a rigid-motion fit) and returns its
pixel, flow, G d (eq. 15) and a validity flag. The association is given once at
reset (the followed robot's pixel) and kept by tracking; the world state is
never read.

Cost and memory per camera are fixed: the consensus works on ``K x m`` moments
and ``(hypotheses x K)`` residuals, the grouping on the ``C`` =
:data:`CANDIDATES` points nearest the prediction, and a batch is processed in
chunks of :data:`CHUNK_CAMERAS` cameras.
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import numpy as np

from ..backend import Backend, get_backend
from ..checks import check_integer
from ..extras import resolve_threads, row_blocks, run_in_threads
from ..geometry.camera import interaction_matrices
from ..numerics import RIDGE, TINY, chi2_quantiles, connected_components, masked_quantile
from ..vision.config import SensorConfig
from ..vision.noise import hash_keys, uniform_pair
from . import estimators
from .estimators import (
    INLIER_PROBABILITY,
    PAIR_RIDGE,
    REFIT_RIDGE,
    SCALE_QUANTILE,
    consensus_from_moments,
    ego_motion_from_moments,
    flow_moments,
    rigid_motion_frames,
)
from .segmentation import LINK_FACTOR, LINK_NEIGHBOUR

__all__ = ["VisionPipeline", "track_geometry", "GATE_WIDENING", "GATE_CAP", "RIGID_RESIDUAL_FACTOR",
           "CANDIDATES", "WARM_HYPOTHESES", "SCORE_POINTS", "WARM_KEEP", "WARM_SCALE_GROWTH", "PREDICTION_BOUND",
           "CHUNK_CAMERAS", "pipeline_constants"]

GATE_WIDENING = 0.1
"""The search gate grows by this fraction of ``sensor.gate`` per step the robot stays lost ..."""
GATE_CAP = 4.0
"""... up to this multiple of ``sensor.gate``."""
RIGID_RESIDUAL_FACTOR = 4.0
"""A group point is dropped when its rigid-fit residual exceeds this multiple of the consensus threshold tau^2."""
CANDIDATES = 48
"""Points the grouping looks at: the unexplained points nearest the one found near the prediction.
Three robots' footprints (16 points each) fit; with fewer unexplained points the grouping is the
all-pairs one exactly."""
WARM_HYPOTHESES = 2
"""Random pairs tried beside the warm start (the cold start tries ``sensor.n_hypotheses``)."""
SCORE_POINTS = None
"""The consensus makes and scores its hypotheses (the warm start's new frame, the noise scale, the
MSAC scores) on the first this many valid points of a camera (row order), then takes the inliers
and refits on all of them; None: all points. Read, like ``estimators.N_REFITS``, when a
:class:`VisionPipeline` is built."""
WARM_KEEP = 0.8
"""A warm-started consensus is kept when it explains at least this share of last step's inlier fraction ..."""
WARM_SCALE_GROWTH = 4.0
"""... and its noise variance grew by less than this factor; otherwise the camera is refitted cold."""
PREDICTION_BOUND = 1e3
"""[normalised image units] a lost robot's predicted pixel is clipped to this box: eq. (12) integrated from
huge own motion (large applied actions) would otherwise grow past float32's range (observations of
inf); any prediction this far outside the image (radius 1) matches no point, bounded or not."""
CHUNK_CAMERAS = 128
"""Cameras processed together: bounds the working memory (about 0.4 MB per camera cold, less warm)."""


_ROW_STATE = ("pred", "flow", "own", "gd", "lost", "u_last", "frames_last", "inlier_share", "noise_var", "keys",
              "draw_count")
"""Every per-camera array of :class:`VisionPipeline`'s state (:meth:`~VisionPipeline.resize`)."""

MIN_BLOCK_CAMERAS = 16
"""With threads, the compiled pipeline's blocks hold at least this many cameras: smaller ones cost more than they
save."""
_COMPILED = "omniform_env.perception.compiled"   # the update compiled (numba): Backend.kernels


class PipelineConstants(NamedTuple):
    """The module constants the compiled pipeline reads (by name: numba reads a named tuple's fields)."""

    quantile: float
    pair_ridge: float
    refit_ridge: float
    n_refits: int
    ridge_floor: float
    tiny: float
    score_points: int
    link_factor: float
    link_neighbour: int
    widening: float
    cap: float
    rigid_factor: float
    warm_keep: float
    scale_growth: float
    pred_bound: float


def pipeline_constants() -> PipelineConstants:
    """The module constants as they are now (``score_points`` 0: all points, :data:`SCORE_POINTS` None)."""
    return PipelineConstants(
        quantile=SCALE_QUANTILE, pair_ridge=PAIR_RIDGE, refit_ridge=REFIT_RIDGE,
        n_refits=check_integer(estimators.N_REFITS, "estimators.N_REFITS", low=0), ridge_floor=RIDGE, tiny=TINY,
        score_points=_score_points(SCORE_POINTS), link_factor=LINK_FACTOR, link_neighbour=int(LINK_NEIGHBOUR),
        widening=GATE_WIDENING, cap=GATE_CAP, rigid_factor=RIGID_RESIDUAL_FACTOR, warm_keep=WARM_KEEP,
        scale_growth=WARM_SCALE_GROWTH, pred_bound=PREDICTION_BOUND)


def _score_points(value) -> int:
    """:data:`SCORE_POINTS` checked, as the compiled pipeline reads it (0: all points)."""
    return 0 if value is None else check_integer(value, "SCORE_POINTS", low=1)


_COMPILED_CONSTANTS = pipeline_constants()
"""The default constants (the module's at import)."""


class PipelineSettings(NamedTuple):
    """One pipeline's settings as the compiled pipeline reads them; ``chi_*``: chi-square quantiles by dof."""

    z_ground: float
    dt: float
    gate: float
    min_group_size: int
    candidates: int
    warm_hypotheses: int
    chi_inlier: np.ndarray
    chi_quantile: np.ndarray
    chi_median: np.ndarray


class PipelineState(NamedTuple):
    """The per-camera state the compiled pipeline updates in place (:class:`VisionPipeline`'s arrays of those names)."""

    pred: np.ndarray
    flow: np.ndarray
    own: np.ndarray
    gd: np.ndarray
    lost: np.ndarray
    u_last: np.ndarray
    frames_last: np.ndarray
    inlier_share: np.ndarray
    noise_var: np.ndarray


class PipelineOutputs(NamedTuple):
    """The per-camera estimates the compiled pipeline writes (the keys of :meth:`VisionPipeline.update`)."""

    pixel: np.ndarray
    flow: np.ndarray
    own_motion: np.ndarray
    leader_term: np.ndarray
    valid: np.ndarray


_NO_KEYS = np.zeros(0, dtype=np.uint64)
"""The compiled update's ``keys`` and ``draw_count`` when the cameras are not seeded (its draws handed in)."""


class VisionPipeline:
    """From tracked points to the summary quantities of the followed robot (batched over ``B``).

    One object per stream of observations: the environment's ``segmented`` mode
    runs one on its sensor, the reference policy runs one on ``features``
    observations. State per camera: the followed robot's last pixel (dead-reckoned
    by eq. 12 with the measured own motion and its last G d while it is lost), the
    last estimates, and the last consensus (own motion per frame, inlier fraction,
    noise scale) that warm-starts the next one. Each update searches around the
    robot's pixel moved over one step, within ``gate`` (widening while lost).

    :meth:`update` takes ``points (B, K, 2 + 2m + 1)`` (layout of
    :class:`FeatureSensor`), ``frames (B,)`` valid flow frames, and the
    association ``cue (B, 2)`` with ``cue_valid (B,)`` (given at reset only), and
    returns a dict of ``pixel, flow, own_motion, leader_term (B, 2)`` and
    ``valid (B,)``, never NaN (held values while invalid).

    Keyword options (defaults: the module constants): ``warm_hypotheses`` random
    pairs beside the warm start (``None``: no warm start, every step cold with
    ``sensor.n_hypotheses``), ``candidates`` for the grouping, ``chunk`` cameras
    per pass, ``dtype`` of the geometry (float32: see below).

    Precision: the tracked pixels, the frames' pixels, H for the moments and the
    proximity grouping run in ``dtype``, float32 by default: its rounding, 6e-8
    relative (4e-8 image units on a pixel, 3e-8 image units/s on a flow), is
    about 1e-4 of the sensor's noise (0.1 px = 3.9e-4 image units; flows about
    0.01 image units/s). The moments, every sum and solve, the rigid-motion
    check and the estimates are float64 (``tests/test_tracker.py`` compares
    float32 with float64 on the sensor's output). ``counts`` tallies the consensus paths taken (``warm``, ``cold``,
    ``refit_cold``: a warm start that failed its check).

    ``backend`` (:func:`~omniform_env.backend.get_backend`; None: the default, numba where
    installed) chooses the kernels. ``compiled`` (None: where the backend is compiled and no
    ``noise_std`` is given; True needs numba; False: the NumPy reference) runs the whole
    update as one compiled pass over the cameras
    (:mod:`omniform_env.perception.compiled`): the same algorithm
    and random pairs, its estimates equal to this class's NumPy code up to rounding
    (sums add in another order), so not bit for bit; ``chunk`` does not apply there.
    It runs blocks of cameras on ``threads`` threads (default ``$OMNIFORM_ENV_THREADS``,
    else 1); each block updates only its cameras, so the estimates do not depend on it.

    :attr:`constants` (:class:`PipelineConstants`): the module constants the consensus and
    grouping read (:data:`SCORE_POINTS` and ``estimators.N_REFITS`` among them), taken when the
    pipeline is built; both paths use them.

    ``noise_std``: the flow noise [image units / s per component] handed to the
    consensus (eq. 14's inlier threshold and the rigid check then rest on it) instead of
    its least-quantile estimate per camera and step; None (default): estimated. Image
    flow has heavier tails than the sensor's Gaussian noise, so a scale that sees the
    core puts the threshold below the robots' own noise (the ``image_segmented`` mode
    hands it the tracker's calibrated noise). NumPy path only.
    """

    def __init__(self, z_ground: float, dt: float, config: SensorConfig, batch: int = 1, rng=None, *,
                 warm_hypotheses: int | None = WARM_HYPOTHESES, candidates: int = CANDIDATES,
                 chunk: int = CHUNK_CAMERAS, dtype=np.float32, compiled: bool | None = None,
                 threads: int | str | None = None, noise_std: float | None = None,
                 backend: str | Backend | None = None):
        self.z_ground, self.dt, self.config = float(z_ground), float(dt), config
        # compiled=True asks for numba whatever the default; None: compiled where the backend is (and no noise_std)
        self.backend = get_backend("numba" if compiled and backend is None else backend)
        if compiled and not self.backend.compiled:
            raise ValueError(f"compiled=True needs a compiled backend, got backend={self.backend.name!r}")
        if compiled is None:
            compiled = self.backend.compiled and noise_std is None
        compiled = self.compiled = bool(compiled)
        n = resolve_threads(threads)               # checked whatever the path; the NumPy one runs on one thread
        self.threads = n if compiled else 1
        if noise_std is not None and not float(noise_std) > 0.0:
            raise ValueError(f"noise_std must be > 0 or None, got {noise_std!r}")
        if noise_std is not None and compiled:
            raise ValueError("noise_std is not supported by the compiled pipeline (compiled=True): use the NumPy one")
        self.noise_std = None if noise_std is None else float(noise_std)
        if compiled:
            self.backend.kernels(_COMPILED)           # imported now: a missing numba fails here
        # the compiled pipeline's chi-square quantiles by residual dof (2 per valid frame), computed once
        dof = np.arange(2 * config.window + 1)
        self._chi = tuple(chi2_quantiles(p, dof) for p in (INLIER_PROBABILITY, SCALE_QUANTILE, 0.5))
        self.constants = pipeline_constants()       # both paths read these: the module's values now
        self.m = config.window
        self.rng = np.random.default_rng(rng)
        if warm_hypotheses is not None and int(warm_hypotheses) < 1:
            raise ValueError(f"warm_hypotheses must be >= 1 or None, got {warm_hypotheses!r}")
        for name, value in (("candidates", candidates), ("chunk", chunk)):
            if int(value) < 1:
                raise ValueError(f"{name} must be >= 1, got {value!r}")
        self.warm_hypotheses = None if warm_hypotheses is None else int(warm_hypotheses)
        self.candidates, self.chunk = int(candidates), int(chunk)
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise ValueError(f"dtype must be float32 or float64, got {dtype!r}")
        self._counts = {"warm": 0, "cold": 0, "refit_cold": 0}
        self._pending = np.zeros(3, np.int64)        # the compiled updates' counts since counts was last read
        self._settings = None                        # the compiled pipeline's settings and constants (flat)
        self.resize(batch)

    @property
    def counts(self) -> dict[str, int]:
        """The consensus paths taken so far: ``warm``, ``cold``, ``refit_cold`` (a warm start that failed its
        check)."""
        pending = self._pending
        if np.count_nonzero(pending):                # the compiled kernel adds to it: folded in here
            for key, value in zip(self._counts, pending.tolist()):
                self._counts[key] += value
            pending[:] = 0
        return self._counts

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_draw_work", None)                 # work (the compiled update's draws): made again on use
        return state

    def resize(self, batch: int) -> None:
        self.batch = batch = int(batch)
        self.pred = np.zeros((batch, 2))
        self.flow = np.zeros((batch, 2))
        self.own = np.zeros((batch, 2))
        self.gd = np.zeros((batch, 2))
        self.lost = np.zeros(batch, dtype=np.int64)                # steps since the robot was last found
        # the last consensus, for the warm start: own motion per frame, valid frames, inlier share, noise
        self.u_last = np.zeros((batch, self.m, 2))
        self.frames_last = np.full(batch, -1, dtype=np.int64)      # -1: nothing to start from
        self.inlier_share = np.zeros(batch)
        self.noise_var = np.zeros(batch)
        self.keys = None                                           # counter-based draws: see seed_rows
        self.draw_count = np.zeros(batch, dtype=np.uint64)

    def seed_rows(self, rows, keys) -> None:
        """Draw the hypotheses of cameras ``rows`` from counter-based streams keyed by ``keys`` (uint64).

        After this a camera's random pairs are a function of its key and of the
        number of updates since, not of a shared generator: the same camera gives
        the same estimates whatever else is in the batch (the environment keys
        each camera by its world's sensor key, so world i of a batch reproduces a
        batch of one seeded like world i). Rows not seeded draw from key 0.
        """
        if self.keys is None:
            self.keys = np.zeros(self.batch, dtype=np.uint64)
        self.keys[rows] = keys
        self.draw_count[rows] = 0

    def _draws(self, B: int) -> np.ndarray:
        """Every camera's uniforms for its random pairs, ``(B, T, 2)``, warm then cold."""
        T = (self.warm_hypotheses or 0) + self.config.n_hypotheses
        if self.keys is None:
            return self.rng.random((B, T, 2))
        first, second = uniform_pair(hash_keys(self.keys[:, None], self.draw_count[:, None], np.arange(T)[None]))
        self.draw_count += np.uint64(1)
        return np.stack([first, second], -1)

    def update(self, points, frames, cue, cue_valid, rows=None) -> dict[str, np.ndarray]:
        """One step of every camera (``points (B, K, 2 + 2m + 1)``, ``frames``, ``cue``, ``cue_valid`` per camera).

        ``rows``: update only these cameras of the batch (distinct indices; the arguments then
        hold their rows, in that order); the others' state is left as it is. A seeded camera
        (:meth:`seed_rows`) gets the same estimates either way.
        """
        if rows is not None:
            return self._update_rows(rows, points, frames, cue, cue_valid)
        pts = np.asarray(points)
        if pts.ndim != 3 or pts.shape[-1] != 2 + 2 * self.m + 1:
            raise ValueError(f"points must have shape (B, K, {2 + 2 * self.m + 1}), got {pts.shape}")
        B = pts.shape[0]
        if B != self.batch:
            self.resize(B)
        if not (type(frames) is np.ndarray and frames.dtype == np.int64 and frames.shape == (B,)):
            frames = np.asarray(frames).reshape(B).astype(np.int64, copy=False)    # read, never written
        cue_valid = self._take_cue(cue, cue_valid)
        # every camera's random pairs, warm then cold, drawn up front: a camera's result does not depend
        # on the chunks the batch is cut into, nor on which other cameras needed a cold start
        if self.compiled:                            # the keyed draws made by the kernel, before any camera
            return self._update_compiled(pts, frames, cue_valid)
        draws = self._draws(B)
        out = {"pixel": np.zeros((B, 2)), "flow": np.zeros((B, 2)), "own_motion": np.zeros((B, 2)),
               "leader_term": np.zeros((B, 2)), "valid": np.zeros(B, dtype=bool)}
        for lo in range(0, B, self.chunk):                         # bounded memory: a chunk of cameras at a time
            c = slice(lo, min(lo + self.chunk, B))
            chunk = self._update_chunk(c, pts[c].astype(self.dtype, copy=False), frames[c], cue_valid[c], draws[c])
            for key, value in chunk.items():
                out[key][c] = value
        return out

    def _update_rows(self, rows, points, frames, cue, cue_valid) -> dict[str, np.ndarray]:
        """:meth:`update` of cameras ``rows``: their state taken out, updated as a batch of its own, put back."""
        rows = np.asarray(rows)
        if (rows.ndim != 1 or not np.issubdtype(rows.dtype, np.integer) or np.any(rows < 0)
                or np.any(rows >= self.batch) or np.unique(rows).size != rows.size):
            raise ValueError(f"rows must be distinct camera indices in [0, {self.batch}), got {rows!r}")
        if len(np.asarray(points)) != rows.size:
            raise ValueError(f"points must hold one row per camera of rows ({rows.size}), got {len(points)}")
        part = copy.copy(self)                       # the same settings and counts, the rows' own state
        for name in _ROW_STATE:
            value = getattr(self, name)
            setattr(part, name, None if value is None else value[rows])
        part.batch = rows.size
        out = type(self).update(part, points, frames, cue, cue_valid)      # the class's (not a wrapper of self's)
        for name in _ROW_STATE:
            if getattr(self, name) is not None:
                getattr(self, name)[rows] = getattr(part, name)
        return out

    def _update_compiled(self, pts, frames, cue_valid) -> dict[str, np.ndarray]:
        """The whole update in :func:`~omniform_env.perception.compiled.pipeline_update` (state updated in place).

        Seeded cameras (:meth:`seed_rows`): the kernel makes their draws (``keyed_draws``, the same as
        :meth:`_draws`) into a kept work array and advances ``draw_count``; else the generator's are handed in.
        """
        compiled = self.backend.kernels(_COMPILED)
        B = pts.shape[0]
        if self.keys is None:
            draws, keys, count = self._draws(B), _NO_KEYS, _NO_KEYS
        else:
            shape = (B, (self.warm_hypotheses or 0) + self.config.n_hypotheses, 2)     # as _draws'
            draws, keys, count = self.__dict__.get("_draw_work"), self.keys, self.draw_count
            if draws is None or draws.shape != shape:
                draws = self._draw_work = np.empty(shape)              # work: every entry written each update
        values = np.empty((4, B, 2))                   # one allocation; every row is written by the kernel
        valid = np.empty(B, dtype=bool)
        pixel, flow, own_motion, leader_term = values
        out = {"pixel": pixel, "flow": flow, "own_motion": own_motion, "leader_term": leader_term, "valid": valid}
        # per-camera arrays (inputs, state, outputs), cut into blocks of cameras when there are several threads;
        # everything flat (PipelineState's, PipelineSettings', PipelineConstants' and PipelineOutputs' fields)
        if not (pts.dtype == self.dtype and pts.flags.c_contiguous):
            pts = np.ascontiguousarray(pts, dtype=self.dtype)
        settings = self._settings
        if settings is None:                           # the settings do not change: the tuple made once
            settings = self._settings = (
                self.z_ground, self.dt, float(self.config.gate), int(self.config.min_group_size),
                int(self.candidates), int(self.warm_hypotheses or 0), *self._chi, *self.constants)
        if self.threads <= 1 or B <= MIN_BLOCK_CAMERAS:               # one block (row_blocks): the arrays as they are
            compiled.pipeline_update(pts, frames, cue_valid, draws, keys, count, self.pred, self.flow, self.own,
                                     self.gd, self.lost, self.u_last, self.frames_last, self.inlier_share,
                                     self.noise_var, *settings, pixel, flow, own_motion, leader_term, valid,
                                     self._pending)
            return out
        inputs = (pts, frames, cue_valid, draws, keys, count)      # an empty keys is cut into empty blocks
        state = (self.pred, self.flow, self.own, self.gd, self.lost, self.u_last, self.frames_last, self.inlier_share,
                 self.noise_var)
        outputs = (pixel, flow, own_motion, leader_term, valid)
        n_in, n_state = len(inputs), len(state)

        def block(r):                                 # each block updates only its cameras' rows
            part = np.zeros(3, np.int64)
            compiled.pipeline_update(*r[:n_in + n_state], *settings, *r[n_in + n_state:], part)
            return part
        rows = (*inputs, *state, *outputs)
        found = run_in_threads(block, row_blocks(rows, self.threads, MIN_BLOCK_CAMERAS), self.threads)
        self._pending += np.sum(found, axis=0)
        return out

    def _update_chunk(self, c: slice, pts, frames, cue_valid, draws) -> dict[str, np.ndarray]:
        p, fl, ok, fmask, mid = track_geometry(pts, frames, self.m, self.dt)
        moments = flow_moments(mid, fl, self.z_ground, ok, fmask, backend=self.backend)  # (b, K, m, 6)
        fresh = frames == 0
        inlier, u, tau2 = self._consensus(c, moments, ok, fmask, frames, cue_valid, draws)
        moving = ok & ~inlier & ~fresh[:, None]
        pred = self._predict(c, u, fresh | cue_valid)
        gate = self.config.gate * np.minimum(1.0 + GATE_WIDENING * self.lost[c], GATE_CAP)
        pred_ = pred.astype(self.dtype)
        dpred = _distance(p, pred_[:, None])
        cand, group = self._local_group(p, ok, moving, dpred, pred_, gate.astype(self.dtype), fresh)
        # the group lies in the first R candidates (nearest first): the rigid check and estimates look there
        R = min(int(np.flatnonzero(group.any(0)).max(initial=0)) + 1, group.shape[1]) if group.any() else 1
        cand, group = cand[:, :R], group[:, :R]
        rows = np.arange(cand.shape[0])[:, None]                              # fancy indexing, not take_along_axis
        midc = mid[rows, cand].astype(np.float64)                              # (b, R, m, 2)
        flc = fl[rows, cand].astype(np.float64)
        group = np.where(fresh[:, None], group, self._rigid_check(group, midc, flc, fmask, tau2))
        group_all = np.zeros_like(ok)                                          # the group over all K points
        group_all[rows, cand] = group
        pc = p[rows, cand].astype(np.float64)
        return self._estimates(c, group, group_all, inlier & ok, pc, flc, moments, pred, fresh, cue_valid)

    def _take_cue(self, cue, cue_valid) -> np.ndarray:
        """Where the association is given (reset), it replaces the tracked pixel and clears the state."""
        B = self.batch
        cue_valid = np.asarray(cue_valid, dtype=bool).reshape(B)
        if np.count_nonzero(cue_valid):                          # else nothing changes (.any(): 3 times as long)
            self.pred = np.where(cue_valid[:, None], np.asarray(cue, dtype=np.float64).reshape(B, 2), self.pred)
            self.flow = np.where(cue_valid[:, None], 0.0, self.flow)
            self.lost = np.where(cue_valid, 0, self.lost)
        return cue_valid

    def _consensus(self, c, moments, ok, fmask, frames, cue_valid, draws):
        """Static-ground consensus per camera: warm-started where last step's fit continues, else cold.

        Warm: last step's own motion per frame shifted by one frame (the same tracks, one
        frame older: the sensor measures each frame once), its newest frame filled by eq. (14),
        plus :data:`WARM_HYPOTHESES` random pairs. A warm fit whose inlier share or noise
        scale jumps (:data:`WARM_KEEP`, :data:`WARM_SCALE_GROWTH`) is redone cold. No flow
        yet (``frames = 0``): every valid point counts as static, ``u = 0``.
        """
        b, K = ok.shape
        m = self.m
        inlier, u, tau2 = ok.copy(), np.zeros((b, m, 2)), np.zeros(b)
        last = self.frames_last[c]
        warm = (self.warm_hypotheses is not None) & (last >= 1) & (frames == np.minimum(last + 1, m)) & ~cue_valid
        cold = ~warm & (frames > 0)
        iw = _rows(np.flatnonzero(warm), b)                         # all cameras: a view, not a copy of the moments
        if np.any(warm):
            start = self.u_last[c][iw]
            start = np.concatenate([start[:, 1:], np.full((start.shape[0], 1, 2), np.nan)], 1)
            res = consensus_from_moments(moments[iw], ok[iw], fmask[iw], warm_start=start,
                                         draws=draws[iw, :self.warm_hypotheses], **self._consensus_options())
            share, var = _inlier_share(res[0], ok[iw]), _noise_variance(res[2], fmask[iw])
            keep = (share >= WARM_KEEP * self.inlier_share[c][iw]) & (var <= WARM_SCALE_GROWTH * self.noise_var[c][iw])
            inlier[iw], u[iw], tau2[iw] = res
            cold[np.flatnonzero(warm)[~keep]] = True
            self.counts["warm"] += int(keep.sum())
            self.counts["refit_cold"] += int((~keep).sum())
        n_cold = int(cold.sum())
        ic = _rows(np.flatnonzero(cold), b)
        if n_cold:
            inlier[ic], u[ic], tau2[ic] = consensus_from_moments(moments[ic], ok[ic], fmask[ic],
                                                                 draws=draws[ic, self.warm_hypotheses or 0:],
                                                                 **self._consensus_options())
            self.counts["cold"] += n_cold - int((warm & cold).sum())
        self.u_last[c] = u
        self.frames_last[c] = frames
        self.inlier_share[c] = _inlier_share(inlier, ok)
        self.noise_var[c] = _noise_variance(tau2, fmask)
        return inlier, u, tau2

    def _consensus_options(self) -> dict:
        """:func:`consensus_from_moments`' options from :attr:`constants` (the compiled pipeline's alike)."""
        k = self.constants
        return {"noise_std": self.noise_std, "score_points": k.score_points or None, "n_refits": k.n_refits}

    def _predict(self, c, u, hold) -> np.ndarray:
        """Where the robot should be now: its last pixel moved over one step by eq. (12).

        Uses this step's measured own motion (the static consensus, newest frame)
        and the robot's last G d; ``hold`` (b,) keeps the last pixel (no flow yet, or a new cue).
        """
        last = self.pred[c]
        H_last, _ = interaction_matrices(last, self.z_ground)
        u_now = np.nan_to_num(u[:, -1])
        pred = last + self.dt * (np.einsum("bij,bj->bi", H_last, u_now) + self.gd[c])
        pred = np.clip(pred, -PREDICTION_BOUND, PREDICTION_BOUND)    # finite in float32 too (NaN stays NaN)
        return np.where(hold[:, None], last, pred)

    def _local_group(self, p, ok, moving, dpred, pred, gate, fresh):
        """The followed robot's group among the :data:`CANDIDATES` points nearest it: ``(cand (b, C), group (b, C))``.

        With flow: the unexplained point nearest the prediction, if within ``gate``, and the
        unexplained points in its proximity group (linked within :data:`LINK_FACTOR` times the
        median distance to the :data:`LINK_NEIGHBOUR`-th nearest point, both taken over the
        candidates) within the sensor's gate of it (a robot is compact). Without flow (right
        after reset): the valid points within ``gate`` of the given association. Both are the
        all-pairs grouping's result whenever the candidates hold every eligible point.
        """
        b, K = ok.shape
        C = min(self.candidates, K)
        rows = np.arange(b)
        dmov = np.where(moving, dpred, np.inf)
        j = np.argmin(dmov, axis=1)
        near = dmov[rows, j] < gate
        anchor = np.where(fresh[:, None], pred, p[rows, j])
        eligible = np.where(fresh[:, None], ok, moving)
        d_anchor = np.where(eligible, _distance(p, anchor[:, None]), np.inf)
        cand = np.argpartition(d_anchor, C - 1, axis=1)[:, :C] if C < K else np.broadcast_to(np.arange(K), (b, K))
        dc = d_anchor[rows[:, None], cand]                                     # (b, C)
        order = np.argsort(dc, axis=1, kind="stable")                          # nearest first
        cand, dc = cand[rows[:, None], order], dc[rows[:, None], order]
        radius = np.where(fresh, gate, self.config.gate)
        inside = (dc < radius[:, None]) & (fresh | near)[:, None]
        # proximity components among the candidates
        pc = p[rows[:, None], cand]
        d = _distance(pc[:, :, None], pc[:, None])                            # (b, C, C)
        real = np.isfinite(dc)
        both = real[:, :, None] & real[:, None, :]
        dm = np.where(both & ~np.eye(C, dtype=bool), d, np.inf)
        k = min(LINK_NEIGHBOUR - 1, max(C - 1, 0))
        kth = np.partition(dm, k, axis=-1)[..., k]
        link = LINK_FACTOR * masked_quantile(kth, real, 0.5, empty=0.0)
        comp = connected_components(both & (d <= link[:, None, None]))
        grouped = real & (comp == comp[:, :1])                                 # the anchor's component: column 0
        return cand, inside & np.where(fresh[:, None], True, grouped)

    def _rigid_check(self, group, mid, fl, fmask, tau2) -> np.ndarray:
        """Drop the group's points that one rigid planar motion per frame does not explain (flow = G(p) theta_j).

        ``group (b, C)`` over the candidates' ``mid, fl (b, C, m, 2)``.
        """
        _, G = interaction_matrices(mid, self.z_ground)
        theta = rigid_motion_frames(G, np.where(group[..., None, None], fl, 0.0), group)
        res = ((fl - (G * theta[:, None, :, None, :]).sum(-1)) ** 2 * fmask[:, None, :, None]).sum((-1, -2))
        return group & (res < RIGID_RESIDUAL_FACTOR * tau2[:, None])

    def _estimates(self, c, group, group_all, static, pc, flc, moments, pred, fresh, cue_valid):
        """Pixel and flow of the group, own motion (eq. 14 on the static points but the group), G d (eq. 15)."""
        zg = self.z_ground
        size = group.sum(1)
        valid = size >= self.config.min_group_size
        given = fresh & cue_valid & ~valid                 # the association itself, at reset
        valid |= given

        w = group.astype(np.float64)
        n_ = np.maximum(size, 1)[:, None]
        pixel = np.where(given[:, None], pred, np.einsum("bk,bkc->bc", w, pc) / n_)
        flow = np.einsum("bk,bkc->bc", w, flc[:, :, -1]) / n_
        own = ego_motion_from_moments(moments[:, :, -1], static & ~group_all)
        own_ok = np.all(np.isfinite(own), -1) & ~fresh
        own = np.where(own_ok[:, None], own, np.where(fresh[:, None], 0.0, self.own[c]))
        H, _ = interaction_matrices(pixel, zg)
        gd = flow - np.einsum("bij,bj->bi", H, own)                           # eq. (15)
        valid &= fresh | own_ok

        self.own[c] = own
        # found: its measured pixel; lost: the prediction (dead reckoning) and a wider search
        self.pred[c] = np.where(valid[:, None], pixel, pred)
        self.lost[c] = np.where(valid, 0, self.lost[c] + 1)
        self.flow[c] = np.where(valid[:, None], flow, self.flow[c])
        self.gd[c] = np.where(valid[:, None], gd, self.gd[c])
        return {"pixel": _finite(self.pred[c]), "flow": _finite(self.flow[c]), "own_motion": _finite(own),
                "leader_term": _finite(self.gd[c]), "valid": valid}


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
    mid = np.empty(fl.shape, fl.dtype)
    back = p.copy()                                                          # walking back from the current pixel
    for j in range(m - 1, -1, -1):                                           # over the m frames (m = 5)
        half = (0.5 * dt) * fl[:, :, j]
        mid[:, :, j] = back - half
        back -= half + half
    return p, fl, ok, fmask, mid


def _distance(a, b) -> np.ndarray:
    """Image distance between pixels ``(..., 2)`` (written out: a sum over an axis of 2 is slow)."""
    dx, dy = a[..., 0] - b[..., 0], a[..., 1] - b[..., 1]
    return np.sqrt(dx * dx + dy * dy)


def _rows(index: np.ndarray, n: int):
    """``index`` into ``n`` rows, as ``slice(None)`` when it takes them all (a view instead of a copy)."""
    return slice(None) if index.size == n else index


def _inlier_share(inlier, ok) -> np.ndarray:
    return inlier.sum(1) / np.maximum(ok.sum(1), 1)


def _noise_variance(tau2, fmask) -> np.ndarray:
    """Flow noise variance per component behind a consensus threshold tau^2 (its dof: 2 per valid frame)."""
    return tau2 / chi2_quantiles(INLIER_PROBABILITY, 2 * fmask.sum(1))


def _finite(a: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(a), a, 0.0)                      # nan_to_num(nan=0, posinf=0, neginf=0), cheaper
