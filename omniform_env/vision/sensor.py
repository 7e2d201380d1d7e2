"""The simulated feature tracker: what each follower's camera measures, batched over worlds and followers.

A point is measured in a frame when it lies in the annulus ``r_min <= |p| < r_max``,
is not hidden by another robot's body and is not dropped; a track is usable
when it has been measured in every frame of the window. Pixel noise, outliers
and drop-outs are counter-based pseudo-random functions of (world, camera,
feature, step), each quantity from its own stream (:data:`.noise.SENSOR_STREAMS`),
so a feature seen in several windows carries the same measurement in each, as
with a real tracker. Flows are finite differences of the measured pixels over
one step.

Like a real tracker, the sensor measures each frame once, when it is taken,
and keeps the measurements of the last m + 1 frames of every track in a
per-camera ring buffer (exact, not an approximation: a measurement is a pure
function of its feature, camera pose and step). A floor feature is a cell of the floor grid; a camera
tracks the cells within reach of its own cell (a fixed disk of cell offsets),
and when it moves to another cell its tracks are re-indexed through a dense
table from cell offset to index. A track's length is kept as a run count
(frames in a row in which the point was measured), so a step costs one
frame's work, whatever the window. A row of the output is a track slot: a track
keeps its row while it lives (:class:`FeatureSensor`).

Shapes: W worlds, F followers (cameras), N robots, R points per robot body,
Pf floor features per frame, P = Pf + N R points per camera, S = m + 1 frames.
Image positions are normalised image coordinates (the horizon is the unit
circle), flows are image units per second.
"""

from __future__ import annotations

import math

import numpy as np

from ..backend import Backend, get_backend
from ..extras import resolve_threads, run_in_threads
from ..geometry.camera import image_radius_to_ground_distance
from ..geometry.kinematics import relative_position
from ..numerics import reshape_view
from .config import ROW_ORDER_NAMES, SensorConfig
from .noise import SENSOR_STREAMS, draw_keys, hash_keys, mix, normal_pair, uniform
from .scene import floor_features, sunflower

__all__ = ["FeatureSensor"]

# points per block of work: temporaries stay a few MB whatever the batch
_CHUNK_POINTS = 65536
_MIN_BLOCK_WORLDS = 8      # with threads, blocks of at least this many worlds: smaller ones cost more than they save
_KERNELS = "omniform_env.vision.kernels"      # the per-frame work compiled (numba): Backend.kernels


def _span(ws: np.ndarray):
    """World indices ``ws`` (sorted) as a slice when they are contiguous, so that state reads are views."""
    return slice(int(ws[0]), int(ws[-1]) + 1) if ws.size and ws[-1] - ws[0] + 1 == ws.size else ws


class FeatureSensor:
    """Tracked points of every follower's camera in a batched :class:`~omniform_env.sim.world.FormationWorld`.

    Call :meth:`reset` after the world's reset and :meth:`measure` after every
    reset and step; it returns the features of each follower:
    ``points (W, F, K, 2 + 2m + 1)`` = current pixel, m flows (oldest first,
    zero where the window is not yet full), valid flag; and ``frames (W,)``, the
    number of valid flow frames (0 right after reset, then up to m).

    A row is a track slot (``sensor.row_order: tracks``, the default). A track
    keeps its row while it lives, that is while its point is measured in every
    frame; a floor feature keeps its row when its camera changes cell. A new
    track takes a free row drawn at random (stream ``row`` of world key, camera,
    row and step), so a row index carries no label: not floor or robot, not
    which robot, not the track's age. A lost track's row is all zero (valid 0)
    in the step the track is lost and takes a new track from the next step on,
    so a row that is valid in two steps in a row holds the same track in both.
    When more tracks are usable than rows are free, the tracks that hold a row
    keep it and the free rows go to the new tracks of lowest priority (a
    per-feature draw, no preference for robots). After a reset every row is
    free. With ``row_order: shuffled`` the K usable tracks of lowest priority
    are written instead in a new random order every step (stream ``order``),
    valid rows first. Either way a row holding no track is all zero with
    valid = 0. After :meth:`measure`, ``last_tracked (W, F, P)`` says which
    points had a usable track (before the K budget), floor features first, then
    the robots' points in robot order.

    State per world, O(S F P): the track window ``(F, S, P, 2)`` float32, the
    run counts ``(F, P)``, a cache of the current points' floor position,
    hash and priority (``(F, P)`` each; with the compiled kernels also the
    points in priority order) and the track slots, the point each row holds
    (``(F, K)`` int32; with shuffled rows and the compiled kernels the points'
    order keys ``(F, P)`` instead): about 73 kB with the
    defaults and two followers (P = 421); with the compiled kernels and track slots, also each
    camera's rows as last written (``(F, K (2m + 3))`` in the output's dtype, 27 kB more in float32),
    updated in place from frame to frame (:func:`.kernels.update_rows`). Work is done in blocks of worlds of about
    ``_CHUNK_POINTS`` points, so temporaries stay a few MB whatever W. With the
    compiled kernels, ``threads`` (default ``$OMNIFORM_ENV_THREADS``, else 1; see
    :func:`~omniform_env.extras.resolve_threads`) blocks are measured at once; each
    writes only its own worlds' rows, so the results do not depend on it.
    """

    floor_margin = math.sqrt(2.0)
    """Cells beyond reach whose features are tracked: a feature of the cell at offset o is at least
    |o| - sqrt(2) cells from the camera (both lie inside their cells), so farther ones are never in reach."""

    def __init__(self, world, config: SensorConfig, backend: str | Backend | None = None,
                 threads: int | str | None = None):
        self.world = world
        self.backend = get_backend(world.backend if backend is None else backend)   # default: the world's
        n = resolve_threads(threads)                # checked whatever the backend; the NumPy path runs on one
        self.threads = n if self.backend.compiled else 1
        if self.backend.compiled:
            self.backend.kernels(_KERNELS)                     # imported now: a missing numba fails here
        self.config = cfg = config
        sc = world.scenario
        self.m = m = cfg.window
        S = m + 1
        W, F, N = world.num_worlds, world.num_followers, world.num_robots
        follower_index = np.asarray(world.follower_index)

        # the floor: one feature per grid cell, the cells within reach around the camera's cell
        self.cell = 1.0 / math.sqrt(cfg.texture_density)
        self.visible_range = float(image_radius_to_ground_distance(sc.r_max, sc.z_ground))
        reach = min(self.visible_range, cfg.max_range)
        g = int(math.ceil(reach / self.cell)) + 2
        gx, gy = np.meshgrid(np.arange(-g, g + 1), np.arange(-g, g + 1), indexing="ij")
        offsets = np.stack([gx.ravel(), gy.ravel()], -1)
        self.offsets = offsets[np.linalg.norm(offsets, axis=1) * self.cell <= reach + self.floor_margin * self.cell]
        self._box = g
        self._offset_index = np.full((2 * g + 1, 2 * g + 1), -1, dtype=np.int64)   # cell offset -> index
        self._offset_index[self.offsets[:, 0] + g, self.offsets[:, 1] + g] = np.arange(len(self.offsets))
        # beyond max_range a floor feature is not detected (only binds when max_range < the visible range)
        self._range_limit = cfg.max_range if cfg.max_range < self.visible_range else None

        # the robots: a sunflower of points on each body
        self.body = sunflower(cfg.robot_points, 0.9 * sc.robot_radius)
        R = cfg.robot_points
        self.robot_of_point = np.repeat(np.arange(N), R)                     # (N R,)
        self.robot_ids = (np.uint64(1) << np.uint64(62)) + np.arange(N * R, dtype=np.uint64)
        Pf = len(self.offsets)
        self.num_floor = Pf
        P = Pf + N * R
        self._owner = np.concatenate([np.full(Pf, -1), self.robot_of_point])  # robot a point is on, (P,)
        self._own = self._owner[None, :] == follower_index[:, None]           # (F, P): the camera's own body
        self._follower_index = follower_index
        self._body_x, self._body_y = np.tile(self.body[:, 0], N), np.tile(self.body[:, 1], N)   # (N R,) each
        self._not_self = np.arange(N)[None, :] != follower_index[:, None]  # (F, N): robots other than the camera's

        # occlusion: a robot can hide a visible point when its centre's squared distance from the camera
        # is in [low, high) (not overlapping the camera, not beyond the visible range plus a body); a short
        # body leaves visible the floor beyond this share of a point's distance (0: a tall body)
        radius, z = float(sc.robot_radius), float(sc.z_ground)
        self._hider_d2 = ((2.0 * radius) ** 2, ((self.visible_range + radius) ** 2 + radius * radius) * (1.0 + 1e-9))
        self._visible_behind = max(1.0 - cfg.body_height / abs(z), 0.0)

        # the compiled kernels' scalar arguments (vision/kernels.py), in their order
        st = SENSOR_STREAMS
        self._kernel_constants = {
            "projection": (z, float(sc.r_min), float(sc.r_max),
                           math.inf if self._range_limit is None else self._range_limit ** 2, radius,
                           self._visible_behind, *self._hider_d2),
            "cells": (st.offset("floor_jitter"), st.offset("priority")),
            "draws": (float(cfg.dropout), float(cfg.outlier_fraction), st.offset("dropout"),
                      st.offset("pixel_noise"), st.offset("outlier"), st.offset("outlier_error"), st.offset("order")),
            "noise": (cfg.pixel_noise_px * cfg.pixel, cfg.outlier_px * cfg.pixel,
                      float(cfg.quantization_px * cfg.pixel) if cfg.quantization_px > 0 else 0.0),
            "rows": st.offset("row"),
        }

        # per-world state
        self.key = np.zeros(W, dtype=np.uint64)
        self.frames = np.zeros(W, dtype=np.int64)         # valid frames - 1 = valid flow frames
        self.last_step = np.full(W, -1, dtype=np.int64)
        self._started = np.zeros(W, dtype=bool)
        self._all_started = False
        self._every = np.arange(W)                        # every world's index (read only)
        self._head = np.zeros(W, dtype=np.int64)          # ring slot of the newest frame
        self._slot_step = np.zeros((W, S), dtype=np.int64)
        self._base = np.zeros((W, F, 2), dtype=np.int64)  # each camera's floor cell in the newest frame
        # the track window: measured pixels of the current points in each ring slot, (W, F, S, P, 2),
        # a camera's frames side by side (the rows read them together).
        # float32 is exact when the quantisation step is a power of two of the image units (the
        # default 1/8 px = 2^-11); otherwise it adds < 6e-8 image units, 1.5e-4 of the 0.1 px noise
        self._hist = np.zeros((W, F, S, P, 2), dtype=np.float32)
        # frames in a row (ending now) in which each point was measured, capped at S
        self._run = np.zeros((W, F, P), dtype=np.int8 if S < 127 else np.int32)
        # the current floor features and every point's hash, refreshed when a camera changes cell
        self._floor_xy = np.zeros((W, F, 2, Pf))         # x row, y row
        self._point_hash = np.zeros((W, F, P), dtype=np.uint64)
        self._priority = np.zeros((W, F, P))
        # the compiled path's points of each camera by increasing priority (refreshed with the priorities)
        compiled = (W, F, P) if self.backend.compiled else (0, F, P)
        self._by_priority = np.zeros(compiled, dtype=np.int32)
        # the rows: track slots (the point each row holds, -1 free), or the points' order keys of the
        # newest frame (shuffled rows, compiled path)
        K = cfg.max_features
        self.tracks = cfg.row_order == ROW_ORDER_NAMES.index("tracks")
        self._row_point = np.full((W if self.tracks else 0, F, K), -1, dtype=np.int32)
        self._row_ids = (np.uint64(2) << np.uint64(62)) + np.arange(K, dtype=np.uint64)   # a row's hash key
        self._order_key = np.zeros((0, F, P) if self.tracks else compiled)
        self.last_tracked = np.zeros((W, F, P), dtype=bool)
        # the compiled track slots' rows as last written, updated in place from frame to frame
        # (kernels.update_rows): frames stored per world, the frame the rows hold, the rows that took a
        # new track since; the rows themselves (W, F, K (2m + 3)) in the output's dtype, made on first use
        self._frame_count = np.zeros(W, dtype=np.int64)
        self._rows_frame = np.full(W, -1, dtype=np.int64)
        self._row_new = np.zeros(self._row_point.shape if self.backend.compiled else (0, F, K), dtype=bool)
        self._rows_state = None

    # ------------------------------------------------------------------ public

    def reset(self, rng, mask: np.ndarray | None = None) -> None:
        """Start new tracks in the worlds of ``mask`` (``(W,)`` bool, all when None), after the world's reset.

        ``rng``: one generator for the batch, or a sequence of one generator per
        world (``FormationBatch.world_rngs``): then each reset world draws its key
        from its own, so its measurements do not depend on the batch it is in.
        Draws one key per reset world and measures the first frame.
        """
        w = self.world
        idx = np.arange(w.num_worlds) if mask is None else np.flatnonzero(mask)
        self.key[idx] = draw_keys(rng, idx)
        self.frames[idx] = 0
        self.last_step[idx] = w.step_count[idx]
        self._started[idx] = True
        self._all_started = bool(self._started.all())
        if self.tracks:
            self._row_point[idx] = -1                     # every row free
        self._record(idx, fresh=True)

    def measure(self, out: np.ndarray | None = None, start: int | None = None,
                worlds: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Measure a new frame in the worlds that stepped; return ``(points (W, F, K, 2 + 2m + 1), frames (W,))``.

        See the class docstring for the layout. Calling it twice without a step
        returns the same values. ``out``: an array of that shape (float64 or
        float32, e.g. a view into an observation) to write the points into
        instead of a new float64 one; float32 holds the float64 values rounded
        once (flows are computed in float64 first). With ``start``, ``out`` is a
        ``(W, F, L)`` array (e.g. the whole observation) and the points, row after
        row, go to ``out[..., start:start + K (2m + 3)]``; the points returned are
        a view of them. The compiled kernels write a C-contiguous ``out`` fastest.
        ``worlds``: with ``out``, the worlds (sorted indices) whose points may differ from
        what ``out`` holds, e.g. the worlds just reset when ``out`` holds the last call's
        points; the compiled kernels then write only theirs (None: every world).
        """
        if not self._all_started:
            raise RuntimeError("FeatureSensor.measure() called before reset() of every world")
        w = self.world
        if self.backend.compiled:                                          # the bookkeeping in one pass
            moved = np.empty(w.num_worlds, dtype=bool)
            n = self.backend.kernels(_KERNELS).next_frames(w.step_count, self.last_step, self.frames, self.m, moved)
            fused = self._rows_after_frame(out, start) if n == w.num_worlds else None
            if fused is not None:                     # every world stepped: each block's rows right after its frame
                points, rows, first, state, tracked = fused
                self._record(self._every, fresh=False, rows=(rows, first, state, tracked))
                self.last_tracked = tracked
                return points, self.frames.copy()
            if n:
                self._record(self._every if n == w.num_worlds else np.flatnonzero(moved), fresh=False)
            if worlds is not None and out is not None:                       # those, and every world that stepped
                worlds = np.union1d(np.asarray(worlds, dtype=np.int64), np.flatnonzero(moved))
            else:
                worlds = None
            return self._assemble(out, start, worlds), self.frames.copy()
        moved = w.step_count != self.last_step
        if moved.any():
            every = moved.all()                                              # the common case: no fancy indexing
            idx = np.arange(w.num_worlds) if every else np.flatnonzero(moved)
            if every:                                                        # first: the rows' tracks need them
                np.minimum(self.frames + 1, self.m, out=self.frames)
            else:
                self.frames[idx] = np.minimum(self.frames[idx] + 1, self.m)
            self._record(idx, fresh=False)
            self.last_step = w.step_count.copy()
        return self._assemble(out, start), self.frames.copy()

    # ------------------------------------------------------------------ one new frame

    def _chunks(self, idx: np.ndarray, threads: int = 1):
        """``idx`` in blocks of worlds holding about ``_CHUNK_POINTS`` points each (at least ``threads`` blocks)."""
        n = max(1, _CHUNK_POINTS // (self.world.num_followers * self._hist.shape[3]))
        if threads > 1:                                  # but not blocks too small to pay for a thread
            n = max(_MIN_BLOCK_WORLDS, min(n, -(-idx.size // threads)))
        for start in range(0, idx.size, n):
            yield idx[start:start + n]

    def _record(self, idx: np.ndarray, fresh: bool, rows: tuple | None = None) -> None:
        """Measure the current frame of worlds ``idx`` and push it into their track window.

        ``fresh``: the first frame after a reset (every track starts again). Blocks of
        worlds run on :attr:`threads` threads (each touches only its own worlds' state).
        ``rows``: :meth:`_rows_after_frame`'s ``(rows, first, state, tracked)``: each block's rows are
        written right after its frame (one thread), while its newest frame and track counts are in cache.
        """
        single = self.threads == 1 and idx.size * self.world.num_followers * self._hist.shape[3] <= _CHUNK_POINTS
        if self.backend.compiled:
            trig = self.world.pose_trig()                                    # taken here once, read by every block
            if single:                                                       # one block (a small batch)
                self._record_compiled(idx, fresh, trig, self._frame_work(idx.size), rows)
                return
            if self.threads == 1:                 # blocks one after another: the same work arrays, still in cache
                for ws in self._chunks(idx):
                    self._record_compiled(ws, fresh, trig, self._frame_work(ws.size), rows)
            else:                                 # blocks at once: each its own work arrays
                run_in_threads(lambda ws: self._record_compiled(ws, fresh, trig), self._chunks(idx, self.threads),
                               self.threads)
            return
        if single:
            self._record_block(idx, fresh)                                   # one block (a small batch)
        else:
            run_in_threads(lambda ws: self._record_block(ws, fresh), self._chunks(idx, self.threads), self.threads)

    def _record_block(self, ws: np.ndarray, fresh: bool) -> None:
        """:meth:`_record` of one block of worlds ``ws``."""
        if self.backend.compiled:
            self._record_compiled(ws, fresh)
            return
        S = self.m + 1
        sel = _span(ws)                                                  # a slice when contiguous: views
        poses = self.world.poses[sel]                                     # (n, N, 3)
        cams = poses[:, self._follower_index]                            # (n, F, 3)
        base = np.floor(cams[..., :2] / self.cell).astype(np.int64)      # (n, F, 2)
        if fresh:
            head = np.zeros(ws.size, dtype=np.int64)
            self._refresh_floor(ws, base, np.ones(base.shape[:2], bool), fresh=True)
        else:
            head = (self._head[sel] + 1) % S
            shift = base - self._base[sel]
            moved_cell = (shift[..., 0] != 0) | (shift[..., 1] != 0)        # np.any over 2: a third of the time
            if moved_cell.any():
                self._refresh_floor(ws, base, moved_cell, fresh=False)
                self._shift_tracks(ws, shift, moved_cell)

        step = self.world.step_count[sel]
        qx, qy = self._scene_points(sel, cams, poses)                    # (n, F, P) each
        px, py, rho, seen = self._visible(qx, qy)
        self._hide_occluded(cams, poses, qx, qy, rho, seen)
        frame, seen = self._measurements(sel, px, py, seen, step)
        if fresh:
            self._run[sel] = seen
        else:
            prev_run = self._run[sel]
            np.minimum(prev_run, self.m, out=prev_run)
            prev_run += 1
            prev_run *= seen
            self._run[sel] = prev_run
        self._hist[ws, :, head] = frame
        self._base[sel] = base
        self._slot_step[ws, head] = step
        self._head[sel] = head
        if self.tracks:
            self._assign_rows(ws, sel, step)

    def _refresh_floor(self, ws: np.ndarray, base: np.ndarray, which: np.ndarray, fresh: bool) -> None:
        """Floor features around the new cell ``base (n, F, 2)`` of the cameras ``which (n, F)``.

        Each cell holds one feature, jittered inside the cell by a hash of
        (world key, cell) (:mod:`.scene`). Also caches every point's hash
        (world key, camera, feature) and its selection priority; ``fresh`` (after
        a reset, new key) does the robots' points too.
        """
        wi, fi = np.nonzero(which)
        w_idx = ws[wi]
        key = self.key[w_idx][:, None]                                       # (c, 1)
        cells = base[wi, fi][:, None, :] + self.offsets[None]                # (c, Pf, 2)
        xy, cell_hash = floor_features(key, cells, self.cell)
        self._floor_xy[w_idx, fi] = np.moveaxis(xy, -1, 1)
        if fresh:
            ids = np.concatenate([cell_hash, np.broadcast_to(self.robot_ids, (len(w_idx), len(self.robot_ids)))], -1)
            part = slice(None)
        else:
            ids, part = cell_hash, slice(0, self.num_floor)
        h = hash_keys(key, fi[:, None], ids)
        self._point_hash[w_idx, fi, part] = h
        self._priority[w_idx, fi, part] = uniform(SENSOR_STREAMS.word(h, "priority"))

    def _lookup(self, offsets: np.ndarray) -> np.ndarray:
        """Index of each integer cell offset ``(..., 2)`` in :attr:`offsets`, -1 where it is not kept."""
        g = self._box
        inside = np.all(np.abs(offsets) <= g, -1)
        c = np.clip(offsets + g, 0, 2 * g)
        return np.where(inside, self._offset_index[c[..., 0], c[..., 1]], -1)

    def _shift_tracks(self, ws: np.ndarray, shift: np.ndarray, which: np.ndarray) -> None:
        """Re-index the floor tracks of cameras ``which (n, F)`` whose cell moved by ``shift (n, F, 2)``.

        Feature j of the new cell is the feature at offset ``offsets[j] + shift``
        of the old one; features that were not kept start with a zero run. A track
        slot holding a floor feature holds it by its new index (-2 where it was not kept).
        """
        wi, fi = np.nonzero(which)
        w_idx, Pf = ws[wi], self.num_floor
        old = self._lookup(self.offsets[None] + shift[wi, fi][:, None, :])  # (c, Pf)
        kept = old >= 0
        old = np.maximum(old, 0)
        run = np.take_along_axis(self._run[w_idx, fi, :Pf], old, -1)
        self._run[w_idx, fi, :Pf] = np.where(kept, run, 0)
        self._hist[w_idx, fi, :, :Pf] = np.take_along_axis(self._hist[w_idx, fi, :, :Pf], old[:, None, :, None], 2)
        if self.tracks:                               # a row's floor feature by its new index; -2: left the disk
            rows = self._row_point[w_idx, fi]                                        # (c, K)
            floor = (rows >= 0) & (rows < Pf)
            new = self._lookup(self.offsets[np.where(floor, rows, 0)] - shift[wi, fi][:, None, :])
            self._row_point[w_idx, fi] = np.where(floor, np.where(new >= 0, new, -2), rows)

    def _scene_points(self, ws: np.ndarray, cams: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every point each camera can see, in its frame (eq. 5's R_f^T (T - T_f)): ``x, y (n, F, P)``, floor first."""
        pose = poses[:, self.robot_of_point]                                 # (n, N R, 3)
        c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
        bx, by = self._body_x, self._body_y
        n, F, Pf = cams.shape[0], cams.shape[1], self.num_floor
        X = np.empty((n, F, Pf + len(bx)))
        Y = np.empty_like(X)
        floor = self._floor_xy[ws]                                           # (n, F, 2, Pf)
        X[..., :Pf], Y[..., :Pf] = floor[:, :, 0], floor[:, :, 1]
        X[..., Pf:] = (pose[..., 0] + c * bx - s * by)[:, None]              # robot points in the world
        Y[..., Pf:] = (pose[..., 1] + s * bx + c * by)[:, None]
        dx, dy = X - cams[..., 0:1], Y - cams[..., 1:2]                      # as kinematics.relative_position
        c, s = np.cos(cams[..., 2:3]), np.sin(cams[..., 2:3])
        return c * dx + s * dy, -s * dx + c * dy

    def _visible(self, qx: np.ndarray, qy: np.ndarray) -> tuple[np.ndarray, ...]:
        """Eq. (1) images of ground points ``(qx, qy)``: ``(x, y, ground distance, seen)``, each ``(n, F, P)``.

        ``seen``: in the annulus ``r_min <= r < r_max`` and not on the camera's own body.
        """
        sc = self.world.scenario
        z = float(sc.z_ground)
        rho2 = qx * qx + qy * qy
        lam = -z + np.sqrt(rho2 + z * z)                                     # eq. (1)'s lambda
        px, py = qx / lam, qy / lam
        r = np.sqrt(px * px + py * py)
        seen = (r >= sc.r_min) & (r < sc.r_max) & ~self._own[None]
        if self._range_limit is not None:
            seen[..., :self.num_floor] &= rho2[..., :self.num_floor] < self._range_limit ** 2
        return px, py, np.sqrt(rho2), seen

    def _hide_occluded(self, cams: np.ndarray, poses: np.ndarray, qx: np.ndarray, qy: np.ndarray,
                       rho: np.ndarray, seen: np.ndarray) -> None:
        """Clear ``seen (n, F, P)`` where the ray from the camera to the point passes through another robot's body.

        ``qx, qy, rho``: the points in the camera frame and their ground
        distance ``(n, F, P)``; ``cams (n, F, 3)``, ``poses (n, N, 3)``. A body is a disk of radius R at
        ground level, ``body_height`` tall: it
        hides a point farther along the ray when the ray passes within R of its
        centre. Only the points still seen are tested, and only against the
        robots that can hide a visible point: not the camera's own, not one
        overlapping the camera (robots may drive through each other with
        collisions off: an overlapping body hides nothing), and none beyond the
        visible range plus a body. The candidates are padded (with NaN, which
        hides nothing) to the largest count among the cameras of the block.
        """
        sc = self.world.scenario
        R = sc.robot_radius
        n, F, P = seen.shape
        N = self.world.num_robots
        centres = relative_position(cams[:, :, None, :], poses[:, None, :, :2])   # (n, F, N, 2)
        d2 = (centres ** 2).sum(-1)
        cand = (d2 >= self._hider_d2[0]) & (d2 < self._hider_d2[1])
        cand &= self._not_self[None]
        nc = int(cand.sum(-1).max(initial=0))
        if nc == 0:
            return
        order = np.argsort(~cand, axis=-1, kind="stable")[..., :nc]           # candidates first, (n, F, nc)
        flat = (order + (np.arange(n * F) * N).reshape(n, F, 1)).reshape(-1)  # into the (n F N) robots
        valid = np.take(cand, flat)
        where = np.flatnonzero(seen)                                          # the points still seen, (M,)
        camera = where // P

        # each candidate's centre, squared distance and robot index, NaN where padding: (4, n F nc) -> (4, nc, M)
        per_camera = np.empty((4, n * F * nc))
        per_camera[0] = np.take(centres[..., 0], flat)
        per_camera[1] = np.take(centres[..., 1], flat)
        per_camera[2] = np.take(d2, flat)
        per_camera[3] = order.reshape(-1)
        per_camera[:, ~valid] = np.nan
        per_camera = np.ascontiguousarray(np.moveaxis(per_camera.reshape(4, n * F, nc), -1, 1))
        cx, cy, c2, robot = np.take(per_camera, camera, axis=2)
        x, y, r = np.take(qx, where), np.take(qy, where), np.take(rho, where)
        scale = np.maximum(r, 1e-12)
        along = (x / scale) * cx + (y / scale) * cy                           # (nc, M)
        hides = c2 - along * along < R * R                                    # the ray passes within R
        hides &= along - R < r                                                # the body is nearer than the point
        hides &= along > -R
        low = self._visible_behind
        if low > 0.0:                                                         # a short body: the far floor shows
            hides &= along + R > r * low
        hides &= np.take(self._owner, where % P) != robot                   # a robot hides none of its points
        seen.reshape(-1)[where[np.logical_or.reduce(hides, axis=0)]] = False

    def _measurements(self, ws: np.ndarray, px: np.ndarray, py: np.ndarray, seen: np.ndarray,
                      step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Drop-outs, pixel noise, outliers and quantisation of this frame: ``(frame (n, F, P, 2) float32, seen)``.

        Only the points still seen get noise (gathered into a flat list); the
        others' rows are zero (no track uses them).
        """
        cfg, pixel = self.config, self.config.pixel
        n, F, P = seen.shape
        where = np.flatnonzero(seen)
        step_of = np.take(step.astype(np.uint64), where // (F * P))
        h = mix(np.take(self._point_hash[ws], where) ^ step_of)             # (world, camera, feature, step)
        kept = uniform(SENSOR_STREAMS.word(h, "dropout")) >= cfg.dropout
        where, h = where[kept], h[kept]
        x, y = np.take(px, where), np.take(py, where)
        nx, ny = normal_pair(SENSOR_STREAMS.word(h, "pixel_noise"))
        x += nx * (cfg.pixel_noise_px * pixel)
        y += ny * (cfg.pixel_noise_px * pixel)
        bad = np.flatnonzero(uniform(SENSOR_STREAMS.word(h, "outlier")) < cfg.outlier_fraction)
        if bad.size:
            ex, ey = normal_pair(SENSOR_STREAMS.word(h[bad], "outlier_error"))
            x[bad] += ex * (cfg.outlier_px * pixel)
            y[bad] += ey * (cfg.outlier_px * pixel)
        if cfg.quantization_px > 0:
            qstep = cfg.quantization_px * pixel
            x, y = np.round(x / qstep) * qstep, np.round(y / qstep) * qstep
        frame = np.zeros((n * F * P, 2), dtype=np.float32)
        frame[where, 0] = x
        frame[where, 1] = y
        seen = np.zeros(n * F * P, dtype=bool)
        seen[where] = True
        return frame.reshape(n, F, P, 2), seen.reshape(n, F, P)

    def _assign_rows(self, ws: np.ndarray, sel, step: np.ndarray) -> None:
        """The track slots of worlds ``ws`` after this frame: lost tracks free their rows, new ones take free rows.

        A row whose track is no longer usable (or whose floor feature left the disk, -2) is freed,
        and is zero in this frame's output: it takes no new track before the next frame. The usable
        tracks without a row (the ones of lowest priority when they outnumber the free rows) take
        the rows free before this frame: the new tracks in point order take the free rows in the
        order of this frame's row keys (stream ``row`` of (world key, camera, row, step)), so a row
        index carries no label. ``sel``: ``ws`` as a slice where contiguous; ``step (n,)``.
        """
        rows = self._row_point[sel]                                          # (n, F, K), -1 free
        run = self._run[sel]
        n, F, P = run.shape
        K = rows.shape[-1]
        tracked = run >= (self.frames[sel] + 1)[:, None, None]
        cams = np.arange(n * F).reshape(n, F, 1)
        free = rows == -1                                                    # before this frame
        kept = np.take(tracked, cams * P + np.maximum(rows, 0)) & (rows >= 0)   # the row's track lives on
        holds = np.zeros(n * F * P, dtype=bool)
        holds[(cams * P + rows)[kept]] = True
        new = (tracked & ~holds.reshape(n, F, P)).reshape(n * F, P)
        rows = np.where(kept, rows, -1).reshape(n * F, K)
        n_new, n_free = new.sum(-1), free.reshape(n * F, K).sum(-1)
        over = np.flatnonzero(n_new > n_free)
        if over.size:                                    # the new tracks of lowest priority take the free rows
            priority = np.where(new[over], self._priority[sel].reshape(n * F, P)[over], 2.0)
            last = np.sort(priority, -1)[np.arange(over.size), np.maximum(n_free[over] - 1, 0)]
            new[over] = (priority <= last[:, None]) & (n_free[over] > 0)[:, None]
        if new.any():
            h = hash_keys(self.key[ws][:, None, None], np.arange(F)[None, :, None], self._row_ids)   # (n, F, K)
            h = mix(h ^ step.astype(np.uint64)[:, None, None])
            row_key = np.where(free, uniform(SENSOR_STREAMS.word(h, "row")), 2.0).reshape(n * F, K)
            by_key = np.argsort(row_key, -1)                                 # the free rows first
            cam, point = np.nonzero(new)
            rank = (np.cumsum(new, -1) - 1)[cam, point]
            rows[cam, by_key[cam, rank]] = point
        self._row_point[sel] = rows.reshape(n, F, K)

    def _frame_work(self, n: int, keep: bool = True) -> tuple[np.ndarray, ...]:
        """The work arrays of :func:`.kernels.measure_frame` for a block of ``n`` worlds: ``px, py (n, F, P)``,
        ``where``, ``1 - u``, ``angle``, ``bad``, and ``sine`` (the angles' sines: their cosines go in place).

        ``keep``: kept between steps (the one block of a single-threaded step; they grow to the
        largest block asked for); else new ones (each block of a threaded step: blocks run at once).
        Work arrays are not state: they are left out of a pickle or copy.
        """
        F, P = self.world.num_followers, self._hist.shape[3]
        work = self.__dict__.get("_work") if keep else None
        if work is None or work[0].shape[0] < n:
            c = n * F * P
            work = (np.empty((n, F, P)), np.empty((n, F, P)), np.empty(c, np.int64), np.empty(2 * c),
                    np.empty(2 * c, np.float32), np.empty(c, np.int64), np.empty(2 * c, np.float32))
            if keep:
                self._work = work
        if work[0].shape[0] == n:
            return work
        px, py, where, u, angle, bad, sine = work
        c = n * F * P
        return px[:n], py[:n], where[:c], u[:2 * c], angle[:2 * c], bad[:c], sine[:2 * c]

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_work", None)                      # work arrays (_frame_work), made again on use
        if state.get("_rows_state") is not None:      # the rows as last written: written whole again on use
            state["_rows_state"] = None
            state["_rows_frame"] = np.full(self._rows_frame.shape, -1, dtype=np.int64)
        return state

    def _record_compiled(self, ws: np.ndarray, fresh: bool, trig=None, work=None, rows=None) -> None:
        """:meth:`_record_block` of the NumPy path in compiled passes (``vision/kernels.py``): the cells, the
        cell changes (:meth:`_refresh_floor` and :meth:`_shift_tracks`), the frame and its storage.

        Between the last two NumPy takes the noise's logs, cosines and sines (as
        :func:`.noise.normal_pair`), and the poses' cosines and sines are the world's
        (:meth:`~omniform_env.sim.world.FormationWorld.pose_trig`, or ``trig``, what it returned this
        step), so the values are the same. ``work``: :meth:`_frame_work`'s arrays (None: new ones).
        ``rows``: the rows of these worlds written too (:meth:`_record`).
        """
        kn = self.backend.kernels(_KERNELS)
        k = self._kernel_constants
        world = self.world
        cos_t, sin_t = world.pose_trig() if trig is None else trig         # the world's, taken once per step
        every = ws is self._every                                        # every world: the state itself
        sel = None if every else _span(ws)                               # a slice when contiguous: views
        if every:
            poses, old_base, old_head, step = world.poses, self._base, self._head, world.step_count
        else:
            poses, old_base, old_head, step = world.poses[sel], self._base[sel], self._head[sel], world.step_count[sel]
            cos_t, sin_t = cos_t[sel], sin_t[sel]
        poses = np.ascontiguousarray(poses)
        n, F = poses.shape[0], world.num_followers
        base = np.empty((n, F, 2), dtype=np.int64)
        head = np.empty(n, dtype=np.int64)
        moved = kn.camera_cells(poses, self._follower_index, self.cell, old_base, old_head, self.m + 1, fresh, base,
                                head)
        if fresh or moved:
            kn.change_cells(ws, base, old_base, fresh, self.key, self.offsets, self._offset_index, self._box,
                            self.cell, self.robot_ids, *k["cells"], self._run, self._hist, self._floor_xy,
                            self._point_hash, self._priority, self._by_priority, self._row_point)
        px, py, where, u, angle, bad, sine = self._frame_work(n, keep=False) if work is None else work
        floor_xy, point_hash = (self._floor_xy, self._point_hash) if every else \
            (self._floor_xy[sel], self._point_hash[sel])                # as the cell changes left them
        M, B = kn.measure_frame(floor_xy, poses, cos_t, sin_t, self._follower_index, self._body_x, self._body_y,
                                self.robot_of_point, self._owner, self._own, self._not_self, *k["projection"],
                                point_hash, step, *k["draws"], ws, self._order_key, px, py, where, u, angle, bad)
        # NumPy's log, sine and cosine into the work arrays (the same loops as into new ones: no allocation)
        log_u, angle, sine = np.log(u[:M + B], out=u[:M + B]), angle[:M + B], sine[:M + B]
        np.sin(angle, out=sine)
        np.cos(angle, out=angle)
        kn.store_frame(px, py, where, M, log_u, angle, sine, bad, B, *k["noise"], ws,
                       head, step, base, fresh, self._hist, self._run, self._head, self._slot_step, self._base,
                       self._frame_count)
        if self.tracks:
            kn.assign_rows(ws, self.key, step, self._run, self.frames, self._by_priority, self._row_ids, k["rows"],
                           self._row_point, self._row_new)
        if rows is not None:
            out, first, state, tracked = rows
            kn.update_rows(ws, *self._row_arrays(state), first, out, tracked)

    # ------------------------------------------------------------------ the output

    def _rows(self, out: np.ndarray | None, start: int | None) -> tuple[np.ndarray, np.ndarray, int]:
        """``(points (W, F, K, D), rows (W, F, L), start)``: the points' array and where its rows lie in ``rows``.

        ``rows[w, f, start + i D + d]`` is ``points[w, f, i, d]`` (``measure``'s ``out`` and ``start``).
        """
        w = self.world
        W, F, K, D = w.num_worlds, w.num_followers, self.config.max_features, 2 + 2 * self.m + 1
        shape = (W, F, K, D)
        if start is not None:
            ok = (out is not None and out.ndim == 3 and out.shape[:2] == (W, F) and 0 <= start
                  and start + K * D <= out.shape[2] and out.dtype in (np.float32, np.float64))
            if not ok:
                raise ValueError(f"with start, out must be a float32 or float64 array of shape ({W}, {F}, L) with "
                                 f"start + {K * D} <= L, got {getattr(out, 'dtype', None)} "
                                 f"{getattr(out, 'shape', None)} and start {start!r}")
            part = out[..., start:start + K * D]
            # a view of the rows where they follow each other (always, in a C-contiguous observation)
            return (part.reshape(shape) if out.strides[2] == out.itemsize else reshape_view(part, shape)), out, \
                int(start)
        if out is None:
            out = np.empty(shape)                                             # every row is written
        elif out.shape != shape or out.dtype not in (np.float32, np.float64):
            raise ValueError(f"out must be a float32 or float64 array of shape {shape}, "
                             f"got {out.dtype} {out.shape}")
        if out.flags.c_contiguous:                                            # a view, surely
            return out, out.reshape((W, F, K * D)), 0
        try:
            return out, reshape_view(out, (W, F, K * D)), 0
        except ValueError:                           # a view whose rows do not follow each other: written after
            return out, None, 0

    def _assemble(self, out: np.ndarray | None = None, start: int | None = None,
                  worlds: np.ndarray | None = None) -> np.ndarray:
        """Write each camera's K rows: its track slots, or K tracked points shuffled (class docstring), with their
        window's flows.

        ``worlds``: only these worlds' rows of ``out`` are written (compiled kernels; see :meth:`measure`).
        """
        w, cfg = self.world, self.config
        W, K = w.num_worlds, cfg.max_features
        out, rows, first = self._rows(out, start)
        if self.backend.compiled and cfg.flow_noise == 0:
            if rows is None:                         # into a C-contiguous array, then copied
                out[...] = self._assemble(np.empty(out.shape, out.dtype))
                return out
            some = worlds is not None and len(worlds) < W
            worlds = worlds if some else self._every
            # the worlds not written keep their tracked points
            tracked = self.last_tracked.copy() if some else np.empty(self._run.shape, dtype=bool)
            dt, kn = float(w.scenario.dt), self.backend.kernels(_KERNELS)
            state = self._rows_in(rows.dtype) if self.tracks else None
            if state is not None:                     # the rows of the last frame, updated in place, then copied
                arrays = self._row_arrays(state)
                if self.threads == 1:                                         # one block: no closure, no pool
                    kn.update_rows(worlds, *arrays, first, rows, tracked)
                    self.last_tracked = tracked
                    return out

                def write(ws):
                    kn.update_rows(ws, *arrays, first, rows, tracked)
            elif self.tracks:                         # another dtype than the kept rows': every row written
                def write(ws):
                    kn.track_rows(ws, self._run, self.frames, self._row_point, self._hist, self._head, dt, first,
                                  rows, tracked)
            else:
                arrays = (self._run, self.frames, self._order_key, self._by_priority, self._hist, self._head)

                def write(ws):
                    kn.assemble_rows(ws, *arrays, dt, K, first, rows, tracked)
            # blocks of worlds on several threads, each writing only its worlds' rows
            blocks = [worlds] if self.threads == 1 else np.array_split(
                worlds, max(1, min(self.threads, len(worlds) // _MIN_BLOCK_WORLDS)))
            run_in_threads(write, blocks, self.threads)
            self.last_tracked = tracked
            return out
        tracked = self._run >= (self.frames + 1)[:, None, None]
        self.last_tracked = tracked                                           # before the K budget
        Kc = K if self.tracks else min(K, tracked.shape[-1])
        out[:, :, Kc:] = 0.0                                                  # fewer points than K: padding
        for ws in self._chunks(np.arange(W)):
            sl = slice(ws[0], ws[-1] + 1)
            if self.tracks:                                                   # each row's track, in place
                held = self._row_point[sl]
                chosen, ok = np.maximum(held, 0), held >= 0
            else:
                chosen, ok = self._select(sl, tracked[sl])
            self._window(ws, chosen, ok, out[sl, :, :Kc])
        return out

    def _rows_after_frame(self, out: np.ndarray | None, start: int | None) -> tuple | None:
        """``(points, rows, first, state, tracked)`` where each block's rows can be written right after its frame:
        track slots kept in ``out``'s dtype (:func:`.kernels.update_rows`), no flow noise, one thread; else None."""
        if out is None or not self.tracks or self.threads != 1 or self.config.flow_noise != 0:
            return None
        points, rows, first = self._rows(out, start)
        state = None if rows is None else self._rows_in(rows.dtype)
        if state is None:
            return None
        return points, rows, first, state, np.empty(self._run.shape, dtype=bool)

    def _row_arrays(self, state: np.ndarray) -> tuple:
        """:func:`.kernels.update_rows`' arguments between the worlds and the output: the tracks, the window and
        the kept rows ``state``."""
        return (self._run, self.frames, self._row_point, self._row_new, self._hist, self._head, self._frame_count,
                self._rows_frame, float(self.world.scenario.dt), state)

    def _rows_in(self, dtype) -> np.ndarray | None:
        """The kept rows (compiled track slots) when they are in ``dtype``; made in the first dtype asked for."""
        if self._rows_state is None:
            W, F, K = self._row_point.shape
            self._rows_state = np.zeros((W, F, K * (2 * self.m + 3)), dtype=dtype)
            self._rows_frame.fill(-1)                                     # written whole first
        return self._rows_state if self._rows_state.dtype == dtype else None

    def _select(self, sl: slice, tracked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Shuffled rows: K points per camera by a per-feature priority (no preference for robots), in a new
        order every step.

        Returns indices ``(n, F, K')`` into the P points, K' = min(K, P), usable
        tracks first, and their usable flag.
        """
        K = self.config.max_features
        P = tracked.shape[-1]
        priority = np.where(tracked, self._priority[sl], 2.0)
        if P > K:
            chosen = np.argpartition(priority, K - 1, axis=-1)[..., :K]
        else:
            chosen = np.broadcast_to(np.arange(P), tracked.shape)
        n, F, Kc = chosen.shape
        flat = chosen + (np.arange(n * F) * P).reshape(n, F, 1)             # into the (n F P) points
        ok = np.take(tracked, flat)
        point_hash = np.take(self._point_hash[sl], flat)
        h = mix(point_hash ^ self.last_step[sl, None, None].astype(np.uint64))      # this step's hash
        order_key = uniform(SENSOR_STREAMS.word(h, "order"))
        order = np.argsort(np.where(ok, order_key, 2.0), axis=-1) + (np.arange(n * F) * Kc).reshape(n, F, 1)
        return np.take(chosen, order), np.take(ok, order)

    def _window(self, ws: np.ndarray, chosen: np.ndarray, ok: np.ndarray, out: np.ndarray) -> None:
        """Write the rows ``out (n, F, K', 2 + 2m + 1)`` of the chosen points: current pixel, m flows, valid flag."""
        cfg, m, S = self.config, self.m, self.m + 1
        n, F, Kc = chosen.shape
        P = self._hist.shape[3]
        # the chosen tracks' frames, oldest first: one gather of (x, y) pairs from the ring
        slots = (self._head[ws][:, None] - np.arange(m, -1, -1)[None, :]) % S          # (n, S)
        frame = ((ws[:, None, None, None] * F + np.arange(F)[None, :, None, None]) * S + slots[:, None, None, :]) * P
        pairs = self._hist.view(np.complex64).reshape(-1)
        meas = np.take(pairs, frame + chosen[..., None])                                # (n, F, K', S)
        meas = meas.view(np.float32).reshape(n, F, Kc, S, 2)
        out[..., :2] = meas[:, :, :, -1]
        flows_out = reshape_view(out[..., 2:2 + 2 * m], (n, F, Kc, m, 2))     # a view into out
        first = (m - self.frames[ws])[:, None]                                # first valid slot, (n, 1)
        partial = bool(np.any(first > 0))
        # float64 flows, written in place when out is float64, else rounded once into out: by the
        # division itself when nothing follows it, else after the mask and the noise
        direct = out.dtype == np.float64 or not (partial or cfg.flow_noise > 0)
        flows = flows_out if direct else np.empty(flows_out.shape)
        # differences of float32 measurements: exact on the default 2^-11 grid, else < 1.2e-7 image units
        diff = np.subtract(meas[:, :, :, 1:], meas[:, :, :, :-1])                      # float32
        np.divide(diff, self.world.scenario.dt, out=flows, dtype=np.float64)
        if partial:                                                           # a window not yet full
            flows *= (np.arange(m) >= first)[:, None, None, :, None]          # both frames in the track
        if cfg.flow_noise > 0:
            ph = np.take_along_axis(self._point_hash[ws], chosen, -1)[..., None]      # (n, F, K', 1)
            step = self._slot_step[ws[:, None], slots[:, 1:]][:, None, None, :]      # (n, 1, 1, m)
            h = mix(ph ^ step.astype(np.uint64))                              # the later frame's hash
            noise = np.stack(normal_pair(SENSOR_STREAMS.word(h, "flow_noise")), -1)
            flows += cfg.flow_noise * noise * (np.arange(m) >= first)[:, None, None, :, None]
        if flows is not flows_out:
            flows_out[...] = flows
        out[..., -1] = ok
        if not ok.all():
            np.copyto(out, 0.0, where=~ok[..., None])                         # padding rows
