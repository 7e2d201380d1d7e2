"""The batched simulator core: ``num_worlds`` copies of one task stepped together.

A :class:`TaskSpec` is what a task is, apart from how many worlds run it: a
loaded scenario (overrides applied) and an observation mode. Every front end
(the PettingZoo env, the Gymnasium views, the vectorised adapters, training
configs and checkpoints) turns its ``(scenario, obs_mode, **overrides)`` into one
here, and builds its :class:`FormationBatch` from it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from ..checks import check_integer, check_mask, check_real_array, check_seed, shown
from ..numerics import norm2
from ..sim.scenario import Scenario, load_scenario
from ..sim.world import TERMINATION_REASONS, FormationWorld
from .layouts import layout_table
from .modes import OBSERVATION_MODES, make_observation_model

__all__ = ["TaskSpec", "FormationBatch", "INFO_KEYS", "ACTION_BOUND"]

_KERNELS = "omniform_env.env.kernels"           # actions and rewards compiled (numba): Backend.kernels

ACTION_BOUND = 1e3
"""Without actuator limits, normalised actions are clipped to ``[-ACTION_BOUND, ACTION_BOUND]``.

The paper's unsaturated controller asks for a few times the nominal range at most
(the reference policy holds itself to the same bound); far larger finite actions
(1e38 and up) would make poses, observations and rewards overflow to inf.
"""

INFO_KEYS = ("image_error", "world_error", "pose", "command", "time", "termination_reason")
"""The keys of a follower's info record (:meth:`FormationBatch.infos`), ground truth never observed."""

_REASON_NAMES = [TERMINATION_REASONS[code] for code in sorted(TERMINATION_REASONS)]


@dataclass(frozen=True)
class TaskSpec:
    """A formation task: a validated scenario (overrides applied) and the observation mode.

    Build one with :meth:`of` (a scenario name, YAML path, mapping, Scenario or
    TaskSpec, plus ``obs_mode`` and scenario overrides) or :meth:`from_config`
    (the ``scenario``, ``obs_mode`` and ``scenario_overrides`` keys of a training
    config or a checkpoint's ``config.yaml``); :meth:`batch` runs it in
    ``num_worlds`` worlds. ``obs_mode`` None in :meth:`of` means the scenario's own.
    """

    scenario: Scenario
    obs_mode: str

    @classmethod
    def of(cls, scenario: str | Scenario | dict | TaskSpec = "v_formation", obs_mode: str | None = None,
           **overrides: Any) -> TaskSpec:
        """The task of ``scenario`` with ``obs_mode`` and ``overrides``; a TaskSpec alone is returned as is."""
        if isinstance(scenario, TaskSpec):
            if obs_mode is not None or overrides:
                raise ValueError("a TaskSpec is complete: pass obs_mode and overrides to TaskSpec.of, not beside it")
            return scenario
        if obs_mode is not None and (not isinstance(obs_mode, str) or obs_mode not in OBSERVATION_MODES):
            raise ValueError(f"unknown obs_mode {shown(obs_mode)} (available: {', '.join(OBSERVATION_MODES)}; "
                             f"None: the scenario's)")
        sc = load_scenario(scenario, **overrides)
        return cls(sc, sc.obs_mode if obs_mode is None else obs_mode)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> TaskSpec:
        """The task of a training config: its ``scenario``, ``obs_mode`` and ``scenario_overrides`` keys."""
        if not isinstance(cfg, Mapping) or "scenario" not in cfg:
            raise ValueError(f"a task config needs a 'scenario' key, got {shown(cfg)}")
        overrides = cfg.get("scenario_overrides") or {}
        if not isinstance(overrides, Mapping) or not all(isinstance(k, str) for k in overrides):
            raise ValueError(f"scenario_overrides must be a mapping of scenario keys, got {shown(overrides)}")
        return cls.of(cfg["scenario"], cfg.get("obs_mode"), **overrides)

    def batch(self, num_worlds: int = 1) -> FormationBatch:
        """A :class:`FormationBatch` of ``num_worlds`` worlds of this task."""
        return FormationBatch(self, num_worlds)


STATE_ROBOT_LAYOUT = (
    ("position", 2, "world position (X, Y) of the robot", "mirror heights"),
    ("heading", 2, "(cos theta, sin theta) of its world heading", "-"),
    ("input", 2, "(v, omega) it applied during the last step (0 after reset for followers)", "m/s, rad/s"),
    ("alive", 1, "1 while it runs (leaders always), 0 once a follower has terminated", "-"),
)
"""Block of the global state per robot, robots in scenario order (leaders, then followers)."""
STATE_ROBOT_SIZE = sum(size for _, size, _, _ in STATE_ROBOT_LAYOUT)
STATE_TAIL_LAYOUT = (("progress", 1, "time / duration of the episode, 0 at reset, 1 at truncation", "-"),)
"""Entries of the global state after the N robot blocks."""


def state_size(num_robots: int) -> int:
    """Size of the global state of ``num_robots`` robots: 7 per robot, then the episode's progress."""
    return STATE_ROBOT_SIZE * num_robots + len(STATE_TAIL_LAYOUT)


class FormationBatch:
    """``num_worlds`` copies of one scenario stepped together on ``(W, F, ...)`` arrays.

    This is the simulator core that every front end uses: :class:`FormationEnv`
    is a batch of one; vectorised RL adapters use larger batches. Actions are
    normalised: ``command = action * (v_max, omega_max)``; with actuator limits the
    action is first clipped to [-1, 1], without them (the paper's unsaturated
    controller) the Box is only the nominal range and larger actions are applied,
    up to :data:`ACTION_BOUND` in magnitude (clipped there, so that nothing a step
    returns is ever infinite). Actions must be real numbers (not strings, None,
    complex or booleans), finite for every live follower, of shape ``(W, F, 2)``.

    Reward of follower i per step (zero once it has terminated)::

        r_i = -c(|e_i|) + precision_bonus * exp(-|e_i| / error_scale)
              - effort_weight * || a_i ||^2 - termination_penalty * [ends now]

    with ``e_i`` the true image error of the followed robot (eq. 13's x - x_d,
    y - y_d), ``a_i`` the applied normalised action and ``c`` the scenario's
    ``reward.error_shape``: ``linear`` c(e) = e (default), or ``log``
    c(e) = log(1 + e / error_scale). Both shaping terms reward precision below
    ``error_scale`` (for RL; the metrics never change). The ``log`` cost is large
    and negative everywhere, so ending an episode early can pay more than the
    termination penalty costs; the bounded, positive ``precision_bonus`` does not
    have that failure.

    Seeding: every world has its own generator (:attr:`world_rngs`). ``reset(seed=s)``
    seeds world ``i`` with ``s + i``, and every later reset of world ``i`` (a
    masked reset, an autoreset) draws from that generator alone. So world ``i`` of
    a batch seeded ``s`` runs the same episodes as a batch of one (a
    :class:`FormationEnv`) seeded ``s + i``, whatever the batch size; vectorised
    and one-at-a-time evaluation agree, in the ``oracle`` mode. An observation mode
    whose class sets ``per_world_rngs = True`` gets :attr:`world_rngs` in its
    ``reset`` (and must draw world ``i``'s numbers from ``rngs[i]`` alone); the others
    get :attr:`rng`: world 0's generator in a batch of one, a separate generator
    seeded from ``s`` in larger batches (so the vision modes agree with the batch of
    one only in a batch of one, for now).

    Episodes: :attr:`running` ``(W,)`` is True from a world's reset until it
    truncates or all its followers have terminated; a view whose episode ends
    earlier (the centralised view: at the first termination) says so with
    :meth:`end_episode`. :meth:`check_running` is the views' one "step() called on
    a finished episode" guard; :meth:`step` itself never refuses, since the
    vectorised adapters reset finished worlds themselves.

    Infos: :meth:`infos` builds every front end's per-follower records
    (:data:`INFO_KEYS`); each view picks its keys and its format.

    Global state (:meth:`state`, for a centralised critic): ``(W, 7 N + 1)``,
    robot ``j`` (leaders first, then followers) at ``[7 j, 7 j + 7)``, then:

{state_table}
    """

    __doc__ = __doc__.replace("{state_table}", layout_table(STATE_ROBOT_LAYOUT) + "\n\n"
                              + layout_table(STATE_TAIL_LAYOUT).replace("    0    ", "    7 N  "))

    def __init__(self, scenario: str | Scenario | dict | TaskSpec = "v_formation", num_worlds: int = 1,
                 obs_mode: str | None = None, **overrides: Any):
        num_worlds = check_integer(num_worlds, "num_worlds", low=1)
        self.task = TaskSpec.of(scenario, obs_mode, **overrides)
        self.scenario = sc = self.task.scenario
        self.world = FormationWorld(sc, num_worlds)
        self.obs_mode = self.task.obs_mode
        self.obs_model = make_observation_model(self.obs_mode, self.world, sc.sensor)
        self.num_worlds = self.world.num_worlds
        self.num_followers = self.world.num_followers
        self.action_scale = np.array([sc.v_max, sc.omega_max])
        self.action_bound = 1.0 if sc.actuator_limits else ACTION_BOUND
        self.state_space = spaces.Box(-np.inf, np.inf, (state_size(self.world.num_robots),), np.float32)
        """The Box of one world's :meth:`state`."""
        self.seed(None)
        self.last_action = np.zeros((self.num_worlds, self.num_followers, 2))
        self.running = np.zeros(self.num_worlds, dtype=bool)  # no episode before the first reset
        self._all_running = False                              # running.all(), kept wherever running changes
        self._started = False                                  # step() before the first reset is refused
        # the step's constants, as the compiled kernels take them
        self._num_steps = sc.num_steps
        self._linear = sc.error_shape == "linear" and not sc.precision_bonus > 0.0
        self._reward_args = (float(sc.effort_weight), float(sc.termination_penalty))
        self._no_discarded = np.zeros(0, dtype=bool)

    # ------------------------------------------------------------------ seeding

    def seed(self, seed: int | None) -> None:
        """Seed world ``i``'s generator with ``seed + i`` (fresh entropy for every world when None)."""
        seed = check_seed(seed)
        W = self.num_worlds
        if seed is None:
            self.world_rngs = [np.random.default_rng() for _ in range(W)]
        else:
            self.world_rngs = [np.random.default_rng(seed + i) for i in range(W)]
        self.rng = self.world_rngs[0] if W == 1 else np.random.default_rng(None if seed is None else [W, seed])

    def use_generator(self, rng: np.random.Generator) -> None:
        """A batch of one draws from ``rng`` from now on (a Gymnasium view hands it its ``np_random``)."""
        if self.num_worlds != 1 or not isinstance(rng, np.random.Generator):
            raise ValueError("use_generator takes one numpy Generator, for a batch of one world")
        self.world_rngs = [rng]
        self.rng = rng

    def reset_rngs(self, mask: np.ndarray | None = None) -> list[np.random.Generator]:
        """The generators of the worlds ``mask`` selects (all when None), in world order."""
        idx = range(self.num_worlds) if mask is None else np.flatnonzero(check_mask(mask, self.num_worlds))
        return [self.world_rngs[i] for i in idx]

    # ------------------------------------------------------------------ episodes

    def reset(self, seed: int | None = None, mask: np.ndarray | None = None, out=None) -> np.ndarray:
        """Reset the worlds in ``mask`` (a ``(W,)`` bool array; all when None); returns observations ``(W, F, D)``.

        ``seed`` (None or an integer >= 0) reseeds every world first (world ``i``: ``seed + i``).
        ``out``: the latest observation (what the last :meth:`step` or reset returned), updated
        in place and returned instead of a new one; the ``features`` mode then computes only the
        reset worlds' points again (a partial reset of a few worlds costs a few worlds' work).
        All three are checked before anything changes (``out`` must also be writable).
        """
        seed = check_seed(seed)
        m = None if mask is None else check_mask(mask, self.num_worlds)
        if out is not None:
            self._check_out(out)
        if seed is not None:
            self.seed(seed)
        self.world.reset(self.world_rngs, m)
        self._started = True
        sel = slice(None) if m is None else m
        self.last_action[sel] = 0.0
        self.running[sel] = True
        self._all_running = bool(self.running.all())
        # a mode that declares per_world_rngs gets every world's generator, like the world; others the batch's
        self.obs_model.reset(self.world_rngs if getattr(self.obs_model, "per_world_rngs", False) else self.rng, m)
        if out is None:
            return self.obs_model.observe()
        self.obs_model.observe_into(out, np.arange(self.num_worlds) if m is None else np.flatnonzero(m))
        return out

    def _check_out(self, out) -> None:
        """``reset``'s ``out`` must be an observation of this batch (its layout, dtype and shape)."""
        space = self.obs_model.space()
        boxes = space.spaces if isinstance(space, spaces.Dict) else {None: space}
        for key, box in boxes.items():
            value = out if key is None else (out.get(key) if isinstance(out, dict) else None)
            shape = (self.num_worlds, self.num_followers) + box.shape
            if not isinstance(value, np.ndarray) or value.shape != shape or value.dtype != box.dtype:
                where = "out" if key is None else f"out[{key!r}]"
                raise ValueError(f"{where} must be this batch's latest observation, a {box.dtype} array of shape "
                                 f"{shape}; got {type(value).__name__} {getattr(value, 'dtype', '')} "
                                 f"{getattr(value, 'shape', '')}")
            if not value.flags.writeable:
                raise ValueError(f"{'out' if key is None else f'out[{key!r}]'} is read-only: reset updates it in place "
                                 f"(pass a writable array, or no out)")

    def check_actions(self, actions) -> np.ndarray:
        """Return ``actions`` as ``(W, F, 2)`` float64; non-real, NaN/inf or a wrong shape raise ``ValueError``.

        Entries of followers that have terminated are not checked (they are ignored).
        """
        shape = (self.num_worlds, self.num_followers, 2)
        a = check_real_array(actions, shape, "actions")
        bad = ~np.isfinite(a) & self.world.alive[..., None]
        if bad.any():
            w, f, _ = np.argwhere(bad)[0]
            raise ValueError(f"action of follower_{f} (world {w}) is not finite: {a[w, f].tolist()}")
        return a

    def step(self, actions, *, discarded: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step every world; returns ``obs (W,F,D), rewards (W,F), ended_now (W,F), truncated (W,)``.

        ``RuntimeError`` (nothing changed) before the first :meth:`reset`, and while a world
        that has truncated (``step_count`` at ``num_steps``) is not reset again. A world whose
        followers have all terminated keeps stepping (they are frozen) until it truncates.
        ``discarded`` ``(W,)`` bool: worlds whose step the caller throws away because it resets
        them right after (a next-step autoreset: the batch steps every world at once); they are
        stepped even when they have truncated.
        """
        if not self._started:
            check_real_array(actions, (self.num_worlds, self.num_followers, 2), "actions")  # a bad value first
            raise RuntimeError("step() called before reset(): reset the batch first")
        world, shape = self.world, (self.num_worlds, self.num_followers, 2)
        if world.backend.compiled:              # the same checks, clip and zeroing in one pass (env/kernels.py)
            kn = world.backend.kernels(_KERNELS)
            keep = self._no_discarded if discarded is None else check_mask(discarded, self.num_worlds)
            if type(actions) is np.ndarray and actions.dtype == np.float64 and actions.shape == shape:
                a = actions                     # check_real_array's checks, without its call
            else:
                try:
                    a = check_real_array(actions, shape, "actions")
                except ValueError:
                    self._check_over(discarded)                           # a finished world is said first
                    raise
            applied, commands = np.empty(shape), np.empty(shape)
            was_alive = np.empty(world.alive.shape, dtype=bool)
            over, bad = kn.begin_step(world.step_count, self._num_steps, keep, a, world.alive, float(self.action_bound),
                                      self.action_scale, applied, commands, was_alive)
            if over >= 0:
                self._check_over(discarded)                               # raises, naming the world
            if bad >= 0:
                self.check_actions(a)                                     # raises, naming the follower
            a = applied
        else:
            self._check_over(discarded)
            a = self.check_actions(actions)
            a = np.clip(a, -self.action_bound, self.action_bound)
            a = np.where(world.alive[..., None], a, 0.0)
            commands = a * self.action_scale
            was_alive = world.alive.copy()
        self.last_action = a
        ended = world.advance(commands)               # step, then update_terminations
        obs = self.obs_model.observe()
        sc = self.scenario
        if world.backend.compiled:
            truncated = np.empty(self.num_worlds, dtype=bool)
            if self._linear:                    # the reward and the episodes' ends in one pass
                reward = np.empty(ended.shape)
                self._all_running = kn.end_step(world.followed_pixel(), world.desired, a, ended, was_alive,
                                                *self._reward_args, reward, world.step_count, self._num_steps,
                                                world.alive, self.running, truncated)
                return obs, reward, ended, truncated
            reward = self._reward(a, ended, was_alive)
            self._all_running = kn.episode_ends(world.step_count, self._num_steps, world.alive, self.running,
                                                truncated)
            return obs, reward, ended, truncated
        reward = self._reward(a, ended, was_alive)
        truncated = world.step_count >= sc.num_steps
        self.running &= ~truncated & world.alive.any(axis=1)
        self._all_running = bool(self.running.all())
        return obs, reward, ended, truncated

    def _check_over(self, discarded) -> None:
        """``RuntimeError`` if a world (not ``discarded``) has truncated: :meth:`step` refuses it."""
        over = self.world.step_count >= self.scenario.num_steps
        if discarded is not None:
            over &= ~check_mask(discarded, self.num_worlds)
        if over.any():
            raise RuntimeError(f"step() called on world {int(np.argmax(over))}, which truncated after "
                               f"{self.scenario.num_steps} steps: reset it first (reset(mask=truncated))")

    def _reward(self, a, ended, was_alive) -> np.ndarray:
        """The reward (class docstring) of the applied actions ``a``, in NumPy."""
        sc = self.scenario
        e = self.image_error()
        err = np.sqrt(e[..., 0] * e[..., 0] + e[..., 1] * e[..., 1])    # |e|, as linalg.norm, without its overhead
        cost = np.log1p(err / sc.error_scale) if sc.error_shape == "log" else err
        reward = (-cost - sc.effort_weight * (a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1])
                  - sc.termination_penalty * ended)
        if sc.precision_bonus > 0.0:
            reward = reward + sc.precision_bonus * np.exp(-err / sc.error_scale)
        return np.where(was_alive, reward, 0.0)

    def state(self) -> np.ndarray:
        """The global state of every world, ``(W, 7 N + 1)`` float32 (class docstring): ground truth."""
        w = self.world
        alive = np.concatenate([np.ones((self.num_worlds, w.num_leaders)), w.alive], axis=1)
        th = w.poses[..., 2]
        robots = np.concatenate([w.poses[..., :2], np.cos(th)[..., None], np.sin(th)[..., None], w.inputs,
                                 alive[..., None]], axis=-1)
        progress = (w.step_count / self.scenario.num_steps)[:, None]
        return np.concatenate([robots.reshape(self.num_worlds, -1), progress], axis=1).astype(np.float32)


    def end_episode(self, mask: np.ndarray | None = None) -> None:
        """Mark the episodes of the worlds in ``mask`` (a ``(W,)`` bool array, as for :meth:`reset`; all when None)
        as finished."""
        self.running[slice(None) if mask is None else check_mask(mask, self.num_worlds)] = False
        self._all_running = bool(self.running.all())

    def check_running(self) -> None:
        """Raise ``RuntimeError`` if a world's episode has finished (or never started): reset first."""
        if not self._all_running:             # running.all(), kept by reset, step and end_episode
            world = "" if self.num_worlds == 1 else f" (world {int(np.argmin(self.running))})"
            raise RuntimeError(f"step() called on a finished episode{world}: call reset() first")

    def image_error(self) -> np.ndarray:
        """True image error of the followed robot, ``(W, F, 2)``."""
        return self.world.followed_pixel() - self.world.desired

    def info_table(self) -> np.ndarray:
        """The numeric infos of every follower, a fresh ``(W F, 8)`` float64 table, world-major (row ``k``:
        follower ``k % F`` of world ``k // F``).

        Columns: ``image_error``, ``world_error``, ``pose`` (3), ``command`` (2), ``time``: the values
        of :meth:`infos`, in one compiled pass on the compiled backend.
        """
        w, F = self.world, self.num_followers
        table = np.empty((self.num_worlds * F, 8))
        if w.backend.compiled:
            w.backend.kernels(_KERNELS).info_table(w.followed_pixel(), w.desired, w.poses, w.follower_index, w.parent,
                                                   w.rho_d, w.alpha_d, w.inputs, w.time, table)
            return table
        table[:, 0] = norm2(self.image_error()).ravel()
        table[:, 1] = w.world_error().ravel()
        table[:, 2:5] = w.poses[:, w.follower_index].reshape(-1, 3)
        table[:, 5:7] = w.follower_inputs().reshape(-1, 2)
        table[:, 7] = np.repeat(w.time, F)
        return table

    def infos(self, keys: Sequence[str] = INFO_KEYS) -> list[dict[str, Any]]:
        """A fresh info record per follower and world, ``W * F`` dicts, world-major.

        Record ``k`` is follower ``k % F`` of world ``k // F``. ``keys`` (a subset of
        :data:`INFO_KEYS`, all by default) are: ``image_error`` (float, norm of
        :meth:`image_error`), ``world_error`` (float, distance to the desired slot in
        the followed robot's frame), ``pose`` ((3,) world pose x, y, theta),
        ``command`` ((2,) (v_f, omega_f) applied in the last step), ``time`` (float
        [s]) and ``termination_reason`` (None or a name of ``TERMINATION_REASONS``).
        Ground truth for infos and evaluation, never part of an observation; the
        views choose the keys they report and their format.
        """
        if isinstance(keys, str):
            raise ValueError(f"keys must be a list of info keys, got the string {keys!r} (for one key: [{keys!r}])")
        unknown = [k for k in keys if k not in INFO_KEYS]
        if unknown:
            raise ValueError(f"unknown info key {unknown[0]!r} (available: {', '.join(INFO_KEYS)})")
        w, table = self.world, self.info_table()
        if keys == INFO_KEYS:                                              # the default: rows straight
            pose, command, names = table[:, 2:5], table[:, 5:7], _REASON_NAMES
            return [{"image_error": r[0], "world_error": r[1], "pose": pose[i], "command": command[i], "time": r[7],
                     "termination_reason": names[q]}
                    for i, (r, q) in enumerate(zip(table.tolist(), w.reason.ravel().tolist()))]
        column = {  # each a list of W * F values, built only when asked for
            "image_error": lambda: table[:, 0].tolist(),
            "world_error": lambda: table[:, 1].tolist(),
            "pose": lambda: list(table[:, 2:5]),
            "command": lambda: list(table[:, 5:7]),
            "time": lambda: table[:, 7].tolist(),
        }
        column["termination_reason"] = lambda: [_REASON_NAMES[r] for r in w.reason.ravel().tolist()]
        return [dict(zip(keys, values)) for values in zip(*(column[k]() for k in keys))]
