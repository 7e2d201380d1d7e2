"""The batched simulator: leaders and unicycle followers in ``num_worlds`` worlds at once.

The world knows robots, a formation graph (each follower's parent robot) and
kinematics; it knows nothing of rewards, observations or agents. State is kept
as ``(num_worlds, num_robots, ...)`` arrays, robots ordered leaders first, then
followers. No Python loop over worlds, robots or points runs on the step path.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..backend import Backend, get_backend
from ..checks import check_integer
from ..geometry.camera import desired_pixel, image_radius_to_ground_distance, project
from ..geometry.kinematics import integrate_unicycle, leader_input, relative_position
from ..numerics import norm2
from .scenario import Scenario

__all__ = ["FormationWorld", "LOST_HORIZON", "LOST_BLIND", "COLLISION", "TERMINATION_REASONS"]

_KERNELS = "omniform_env.sim.kernels"           # the step's arithmetic compiled (numba): Backend.kernels


# termination codes, stored per follower (0: running)
LOST_HORIZON, LOST_BLIND, COLLISION = 1, 2, 3
TERMINATION_REASONS = {0: None, LOST_HORIZON: "lost_horizon", LOST_BLIND: "lost_blind",
                       COLLISION: "collision"}

_MAX_RANDOM_SEGMENTS = 64


class FormationWorld:
    """Batched leader-follower world of a :class:`~omniform_env.sim.scenario.Scenario`.

    Attributes (W worlds, L leaders, F followers, N = L + F robots):
        poses: ``(W, N, 3)`` world poses (X, Y, theta).
        inputs: ``(W, N, 2)`` (v, omega) applied during the last step (zero after reset
            for followers; the schedule's value at t = 0 for leaders).
        time: ``(W,)`` simulated time [s].
        alive: ``(W, F)`` False once a follower has terminated (it then stands still).
        reason: ``(W, F)`` termination code (see ``TERMINATION_REASONS``).
        parent: ``(F,)`` robot index each follower follows.
        desired: ``(F, 2)`` desired image position of the followed robot.
    """

    def __init__(self, scenario: Scenario, num_worlds: int = 1, backend: str | Backend | None = None):
        self.scenario = sc = scenario
        # chosen once (omniform_env.backend), and shared by this world's sensor, observation mode and pipeline;
        # compiled: the per-step arithmetic runs in sim/kernels.py (the same numbers bit for bit)
        self.backend = get_backend(backend)
        if self.backend.compiled:
            self.backend.kernels(_KERNELS)               # imported now: a missing numba fails here
        self._trig = None                         # (headings, their cosines, their sines) of pose_trig
        self.num_worlds = W = check_integer(num_worlds, "num_worlds", low=1)
        self.num_leaders = L = len(sc.leaders)
        self.num_followers = F = len(sc.followers)
        self.num_robots = N = L + F
        index = {name: i for i, name in enumerate(sc.robot_names)}
        self.parent = np.array([index[f.follows] for f in sc.followers], dtype=np.int64)
        self.follower_index = L + np.arange(F)
        self.desired = desired_pixel([f.r_d for f in sc.followers], [f.alpha_d for f in sc.followers])
        self.z_ground = sc.z_ground
        self._z_ground = float(sc.z_ground)       # as the kernels take it
        self.alpha_d = np.array([f.alpha_d for f in sc.followers])
        self.rho_d = image_radius_to_ground_distance([f.r_d for f in sc.followers], sc.z_ground)
        self.dt = sc.dt
        self.poses = np.zeros((W, N, 3))
        self.inputs = np.zeros((W, N, 2))
        self.time = np.zeros(W)
        self.step_count = np.zeros(W, dtype=np.int64)
        self.alive = np.ones((W, F), dtype=bool)
        self.reason = np.zeros((W, F), dtype=np.int64)
        self._wh = np.empty((W, N))               # the compiled step's omega h: work, rewritten every substep
        self._dt, self._substeps = float(sc.dt), int(sc.substeps)                 # as the compiled step takes them
        # update_terminations' scalars, as the compiled kernel takes them
        self._end_args = (float(sc.r_min), float(sc.r_max), bool(sc.terminate_lost), bool(sc.terminate_collision))
        self._two_radius = 2.0 * sc.robot_radius
        self._order = self._topological_order()
        # flat indices of each follower's and each followed robot's heading in poses (W, N, 3): poses.take
        rows = np.arange(W)[:, None] * N
        self._heading_of_follower = (rows + self.follower_index) * 3 + 2
        self._heading_of_parent = (rows + self.parent) * 3 + 2
        self._followed_xy = np.zeros((W, F, 2))
        self._followed_pixel = np.zeros((W, F, 2))
        self._segment = None                      # each leader's schedule segment at the last leader_inputs call
        # leader schedules: segment start times (W, L, S) and inputs (W, L, S, 2)
        S = max([len(l_.schedule) for l_ in sc.leaders if l_.schedule is not None]
                + [_MAX_RANDOM_SEGMENTS if any(l_.schedule is None for l_ in sc.leaders) else 1])
        self.seg_start = np.full((W, L, S), np.inf)
        self.seg_input = np.zeros((W, L, S, 2))
        for j, l_ in enumerate(sc.leaders):
            if l_.schedule is not None:
                sched = np.asarray(l_.schedule)
                self.seg_start[:, j, : len(sched)] = sched[:, 0]
                self.seg_input[:, j, : len(sched)] = sched[:, 1:]

    # ------------------------------------------------------------------ set-up

    def _topological_order(self) -> list[int]:
        """Followers ordered so that each comes after the follower it follows."""
        L, order, placed = self.num_leaders, [], set(range(self.num_leaders))
        while len(order) < self.num_followers:
            for i, p in enumerate(self.parent):
                if L + i not in placed and int(p) in placed:
                    order.append(i)
                    placed.add(L + i)
        return order

    def slot_pose(self, parent_pose: np.ndarray, follower) -> np.ndarray:
        """Pose that puts ``parent_pose`` at follower ``follower``'s desired pixel, same heading.

        ``follower`` is an index or an index array broadcasting with ``parent_pose[..., 0]``.
        """
        rho, alpha = self.rho_d[follower], self.alpha_d[follower]
        th = parent_pose[..., 2]
        a = th + alpha
        return np.stack([parent_pose[..., 0] - rho * np.cos(a), parent_pose[..., 1] - rho * np.sin(a), th], -1)

    def reset(self, rngs: np.random.Generator | Sequence[np.random.Generator], mask: np.ndarray | None = None) -> None:
        """Reset the worlds where ``mask`` (``(W,)`` bool, default all) is True.

        ``rngs``: one generator per world (``W`` of them): world ``i`` draws its
        random schedule and initial pose noise from ``rngs[i]`` alone, in a fixed
        order, so that what world ``i`` gets does not depend on the other worlds
        or on the batch size. A single generator serves every reset world in turn.
        """
        sc = self.scenario
        idx = np.arange(self.num_worlds) if mask is None else np.flatnonzero(mask)
        if idx.size == 0:
            return
        gens = [rngs] * idx.size if isinstance(rngs, np.random.Generator) else [rngs[i] for i in idx]
        schedules, noise = self._draw(gens)
        self.time[idx] = 0.0
        self.step_count[idx] = 0
        self.alive[idx] = True
        self.reason[idx] = 0
        self.inputs[idx] = 0.0
        random_leaders = [j for j, l_ in enumerate(sc.leaders) if l_.schedule is None]
        for j, l_ in enumerate(sc.leaders):
            self.poses[idx, j] = l_.pose
        if random_leaders:
            lengths, v, omega = schedules[:, :, 0], schedules[:, :, 1], schedules[:, :, 2]  # (n, R, S)
            starts = np.concatenate([np.zeros(lengths.shape[:2] + (1,)), np.cumsum(lengths, axis=-1)[..., :-1]], -1)
            self.seg_start[idx[:, None], random_leaders] = starts
            self.seg_input[idx[:, None], random_leaders] = np.stack([v, omega], -1)
        names = {f.name: i for i, f in enumerate(sc.followers)}
        for i in self._order:  # parents are placed first; loops over the (few) followers at reset only
            f = sc.followers[i]
            parent_pose = self.poses[idx, self.parent[i]]
            if f.init_offset is not None:
                ox, oy, oth = f.init_offset
                th = parent_pose[:, 2]
                c, s = np.cos(th), np.sin(th)
                pose = np.stack([parent_pose[:, 0] + c * ox - s * oy, parent_pose[:, 1] + s * ox + c * oy,
                                 th + oth], -1)
            else:
                slot = names[f.init_slot_of] if f.init_slot_of is not None else i
                pose = self.slot_pose(parent_pose, slot)
            self.poses[idx, self.num_leaders + i] = pose + noise[:, i]
        self.inputs[idx, : self.num_leaders] = self.leader_inputs()[idx]
        self._refresh()

    def _draw(self, gens: list[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
        """Each reset world's random numbers, from its own generator.

        Returns the random leaders' schedules ``(n, R, 3, S)`` (segment lengths,
        v, omega) and the followers' initial pose noise ``(n, F, 3)``. Per world,
        the order is fixed: each random leader's lengths, v, omega, then each
        follower's (x, y) and theta noise in placement order. The loop runs over
        the reset worlds (at reset only), a few generator calls each.
        """
        sc, S, F = self.scenario, self.seg_start.shape[-1], self.num_followers
        R = sum(l_.schedule is None for l_ in sc.leaders)
        # two calls per world; the same numbers, in the same order, as one uniform(low, high, S) per
        # schedule quantity and one normal(0, sigma, 2) + normal(0, sigma) per follower would give
        u = np.stack([g.random((R, 3, S)) for g in gens]) if R else np.zeros((len(gens), 0, 3, S))
        z = np.stack([g.standard_normal((F, 3)) for g in gens])
        if R:
            low, high = np.array([sc.random_schedule[k] for k in ("segment_duration", "v", "omega")]).T
            u = low[:, None] + (high - low)[:, None] * u
        noise = np.zeros_like(z)
        noise[:, self._order] = z * np.array([sc.init_noise_xy, sc.init_noise_xy, sc.init_noise_theta])
        return u, noise

    # ------------------------------------------------------------------ dynamics

    def leader_inputs(self, time: np.ndarray | None = None) -> np.ndarray:
        """Leaders' scheduled (v, omega) at ``time`` (default: now): ``(W, L, 2)``.

        The segment in force is the last one started by ``time`` (starts are
        sorted). It is found from the one of the previous call, moving forward a
        segment at a time (time only grows within an episode), and searched from
        the start where that one began later (after a reset, or an earlier ``time``):
        the same index as a full search, without comparing every segment on every step.
        """
        if self.backend.compiled:
            out = np.empty((self.num_worlds, self.num_leaders, 2))
            t = self.time if time is None else np.asarray(time, dtype=np.float64)
            self.backend.kernels(_KERNELS).schedule_inputs(self.seg_start, self.seg_input, t, self._segments(), out)
            return out
        t = (self.time if time is None else time)[:, None] + 1e-9         # (W, 1)
        starts, W, L, S = self.seg_start, self.num_worlds, self.num_leaders, self.seg_start.shape[-1]
        wi, li = np.arange(W)[:, None], np.arange(L)[None, :]
        seg = self._segment
        if seg is None or (starts[wi, li, seg] > t).any():
            seg = np.maximum(np.sum(starts <= t[..., None], axis=-1) - 1, 0)    # full search
        else:
            while True:
                nxt = np.minimum(seg + 1, S - 1)
                advance = (nxt > seg) & (starts[wi, li, nxt] <= t)
                if not advance.any():
                    break
                seg = seg + advance
        self._segment = seg
        return self.seg_input[wi, li, seg]

    def _segments(self) -> np.ndarray:
        """The compiled schedule's segments in force at its last reading, ``(W, L)`` (zeros at first)."""
        if self._segment is None:
            self._segment = np.zeros((self.num_worlds, self.num_leaders), dtype=np.int64)
        return self._segment

    def step(self, commands: np.ndarray) -> None:
        """Advance every world by ``dt`` with follower ``commands`` ``(W, F, 2)`` held constant.

        Terminated followers stand still. Leaders follow their schedules, read at
        the start of each substep.
        """
        sc = self.scenario
        h = sc.dt / sc.substeps
        if self.backend.compiled:                  # the same arithmetic in one compiled pass (sim/kernels.py)
            self._step_compiled(commands)
            return
        else:
            u = np.where(self.alive[..., None], commands, 0.0)
            for k in range(sc.substeps):
                ul = self.leader_inputs(self.time + k * h)
                self.inputs[:, : self.num_leaders] = ul
                self.inputs[:, self.num_leaders:] = u
                self.poses = integrate_unicycle(self.poses, self.inputs, h)
        self.step_count += 1
        self.time = self.step_count * sc.dt
        self._refresh()

    def advance(self, commands: np.ndarray) -> np.ndarray:
        """:meth:`step` with ``commands``, then :meth:`update_terminations`: the followers ended now ``(W, F)``.

        Compiled: both in one kernel (the same numbers)."""
        if not self.backend.compiled:
            self.step(commands)
            return self.update_terminations()
        new, self.reason = np.empty(self.alive.shape, dtype=bool), self.reason.copy()
        self._step_compiled(commands, (*self._end_args, self._two_radius, self.reason, new))
        return new

    def _step_compiled(self, commands: np.ndarray, end: tuple | None = None) -> None:
        """:meth:`step` in one kernel (``step_world``); with ``end``, ``advance_world`` and its termination
        arguments after the step's."""
        poses, time = self.poses.copy(), np.empty(self.num_worlds)
        trig = np.empty((2,) + self._wh.shape)                     # the new headings' cosines and sines
        view = np.empty((2, self.num_worlds, self.num_followers, 2))
        kn = self.backend.kernels(_KERNELS)
        args = (self.seg_start, self.seg_input, self.time, self._segments(), commands, self.alive, self._dt,
                self._substeps, poses, self.inputs, self._wh, trig[0], trig[1], self.step_count, time,
                self.follower_index, self.parent, self._z_ground, view)
        if end is None:
            kn.step_world(*args)
        else:
            kn.advance_world(*args, *end)
        self.poses, self.time = poses, time
        self._keep_trig(trig)
        self._keep_view(view)

    # ------------------------------------------------------------------ what each camera sees

    def pose_trig(self) -> tuple[np.ndarray, np.ndarray]:
        """``cos`` and ``sin`` of every robot's heading, ``(W, N)`` each (read-only).

        Taken once per heading: they are kept with the headings they are of and taken
        again when ``poses`` changed since (a step, a reset, or a caller writing to it).
        """
        theta = self.poses[..., 2]
        key = theta.tobytes()                   # the headings' bits: NaNs and signed zeros compared exactly
        kept = self._trig                       # one tuple, replaced whole: safe to read from several threads
        if kept is None or kept[0] != key:
            kept = self._keep_trig(np.stack([np.cos(theta), np.sin(theta)]))
        return kept[1], kept[2]

    def _keep_trig(self, trig: np.ndarray) -> tuple:
        """Keep ``trig (2, W, N)``, the cosines and sines of the current headings, for :meth:`pose_trig`
        (read-only)."""
        trig.flags.writeable = False                                    # and so its views
        kept = self._trig = (self.poses[..., 2].tobytes(), trig[0], trig[1])
        return kept

    def _keep_view(self, view: np.ndarray) -> None:
        """Keep ``view (2, W, F, 2)``: the followed robots in the followers' frames and their pixels (read-only)."""
        view.flags.writeable = False                                    # shared with callers: read-only
        self._followed_xy, self._followed_pixel = view                  # views of it: read-only too

    def _refresh(self) -> None:
        """Recompute what every camera sees of its followed robot (after each reset and step)."""
        if self.backend.compiled:
            cos_t, sin_t = self.pose_trig()
            view = np.empty((2, self.num_worlds, self.num_followers, 2))    # one allocation for both
            self.backend.kernels(_KERNELS).followed_view(self.poses, cos_t, sin_t, self.follower_index, self.parent,
                                                         self._z_ground, view)
            self._keep_view(view)
            return
        self._followed_xy = relative_position(self.poses[:, self.follower_index], self.poses[:, self.parent])
        self._followed_pixel = project(self.followed_point())
        self._followed_xy.flags.writeable = False  # shared with callers: read-only
        self._followed_pixel.flags.writeable = False

    def followed_position(self) -> np.ndarray:
        """Followed robot's ground position in each follower's frame: ``(W, F, 2)``."""
        return self._followed_xy

    def followed_point(self) -> np.ndarray:
        """Followed robot's footprint centre (at ground height) in each follower frame: ``(W, F, 3)``."""
        xy = self.followed_position()
        return np.concatenate([xy, np.full(xy.shape[:-1] + (1,), self.z_ground)], axis=-1)

    def followed_pixel(self) -> np.ndarray:
        """Eq. (1) image of the followed robot in each follower's camera: ``(W, F, 2)``."""
        return self._followed_pixel

    def follower_inputs(self) -> np.ndarray:
        """(v_f, omega_f) applied by each follower in the last step: ``(W, F, 2)``."""
        return self.inputs[:, self.follower_index]

    def external_input(self) -> np.ndarray:
        """d_lf = (F_lf, omega_l) of eq. (12) for each follower: ``(W, F, 3)``."""
        if self.backend.compiled:
            dth = self.poses.take(self._heading_of_parent) - self.poses.take(self._heading_of_follower)
            out = np.empty((self.num_worlds, self.num_followers, 3))
            self.backend.kernels(_KERNELS).leader_inputs_of(self.inputs, self.parent, self._followed_xy, np.cos(dth),
                                                            np.sin(dth), out)
            return out
        return leader_input(self.poses[:, self.follower_index], self.poses[:, self.parent],
                            self.inputs[:, self.parent], relative=self._followed_xy)

    def update_terminations(self) -> np.ndarray:
        """Flag followers that lost their followed robot or collided; return newly ended ``(W, F)``."""
        sc = self.scenario
        p = self.followed_pixel()
        if self.backend.compiled:                  # the collision test too (collisions()) in one pass
            new, self.reason = np.empty(self.alive.shape, dtype=bool), self.reason.copy()
            self.backend.kernels(_KERNELS).end_followers(p, *self._end_args, self.poses, self.follower_index,
                                                         self._two_radius, self.alive, self.reason, new)
            return new
        r = np.sqrt(p[..., 0] * p[..., 0] + p[..., 1] * p[..., 1])         # |p|, as linalg.norm, without its overhead
        code = np.zeros(self.alive.shape, dtype=np.int64)
        if sc.terminate_lost:
            code = np.where(r >= sc.r_max, LOST_HORIZON, code)
            code = np.where(r < sc.r_min, LOST_BLIND, code)
        if sc.terminate_collision:
            code = np.where(self.collisions(), COLLISION, code)
        new = self.alive & (code > 0)
        self.reason = np.where(new, code, self.reason)
        self.alive &= ~new
        return new

    def collisions(self) -> np.ndarray:
        """Followers whose body overlaps any other robot's: ``(W, F)`` bool."""
        xy = self.poses[..., :2]
        dist = norm2(xy[:, self.follower_index, None, :] - xy[:, None, :, :])                 # (W, F, N)
        dist[:, np.arange(self.num_followers), self.follower_index] = np.inf
        return np.any(dist < 2.0 * self.scenario.robot_radius, axis=-1)

    def world_error(self) -> np.ndarray:
        """Distance from each follower to its desired slot in the followed robot's frame: ``(W, F)``."""
        if self.backend.compiled:
            out = np.empty((self.num_worlds, self.num_followers))
            self.backend.kernels(_KERNELS).slot_distance(self.poses, self.follower_index, self.parent, self.rho_d,
                                                         self.alpha_d, out)
            return out
        slots = self.slot_pose(self.poses[:, self.parent], np.arange(self.num_followers))
        return norm2(self.poses[:, self.follower_index, :2] - slots[..., :2])
