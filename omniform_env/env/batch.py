"""The batched simulator core: ``num_worlds`` copies of one task stepped together.

A :class:`TaskSpec` is what a task is, apart from how many worlds run it: a
loaded scenario (overrides applied) and an observation mode. Every front end
(the PettingZoo env, the Gymnasium views, the vectorised adapters, training
configs and checkpoints) turns its ``(scenario, obs_mode, **overrides)`` into one
here, and builds its :class:`FormationBatch` from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..sim.scenario import Scenario, load_scenario
from ..sim.world import TERMINATION_REASONS, FormationWorld
from .modes import make_observation_model

__all__ = ["TaskSpec", "FormationBatch", "INFO_KEYS"]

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
        sc = load_scenario(scenario, **overrides)
        return cls(sc, obs_mode or sc.obs_mode)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> TaskSpec:
        """The task of a training config: its ``scenario``, ``obs_mode`` and ``scenario_overrides`` keys."""
        return cls.of(cfg["scenario"], cfg.get("obs_mode"), **(cfg.get("scenario_overrides") or {}))

    def batch(self, num_worlds: int = 1) -> FormationBatch:
        """A :class:`FormationBatch` of ``num_worlds`` worlds of this task."""
        return FormationBatch(self, num_worlds)


class FormationBatch:
    """``num_worlds`` copies of one scenario stepped together on ``(W, F, ...)`` arrays.

    This is the simulator core that every front end uses: :class:`FormationEnv`
    is a batch of one; vectorised RL adapters use larger batches. Actions are
    normalised: ``command = action * (v_max, omega_max)``; with actuator limits the
    action is first clipped to [-1, 1], without them (the paper's unsaturated
    controller) the Box is only the nominal range and larger actions are applied.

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

    Episodes: :attr:`running` ``(W,)`` is True from a world's reset until it
    truncates or all its followers have terminated; a view whose episode ends
    earlier (the centralised view: at the first termination) says so with
    :meth:`end_episode`. :meth:`check_running` is the views' one "step() called on
    a finished episode" guard; :meth:`step` itself never refuses, since the
    vectorised adapters reset finished worlds themselves.

    Infos: :meth:`infos` builds every front end's per-follower records
    (:data:`INFO_KEYS`); each view picks its keys and its format.
    """

    def __init__(self, scenario: str | Scenario | dict | TaskSpec = "v_formation", num_worlds: int = 1,
                 obs_mode: str | None = None, **overrides: Any):
        self.task = TaskSpec.of(scenario, obs_mode, **overrides)
        self.scenario = sc = self.task.scenario
        self.world = FormationWorld(sc, num_worlds)
        self.obs_mode = self.task.obs_mode
        self.obs_model = make_observation_model(self.obs_mode, self.world, sc.sensor)
        self.num_worlds = self.world.num_worlds
        self.num_followers = self.world.num_followers
        self.action_scale = np.array([sc.v_max, sc.omega_max])
        self.rng = np.random.default_rng()
        self.last_action = np.zeros((self.num_worlds, self.num_followers, 2))
        self.running = np.zeros(self.num_worlds, dtype=bool)  # no episode before the first reset

    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None, mask: np.ndarray | None = None) -> np.ndarray:
        """Reset the worlds in ``mask`` (all when None); returns observations ``(W, F, D)``."""
        if seed is not None:
            self.seed(seed)
        self.world.reset(self.rng, mask)
        m = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.last_action[m] = 0.0
        self.running[m] = True
        self.obs_model.reset(self.rng, mask)
        return self.obs_model.observe()

    def check_actions(self, actions) -> np.ndarray:
        """Return ``actions`` as ``(W, F, 2)`` float64; NaN/inf or a wrong shape raise ``ValueError``."""
        a = np.asarray(actions, dtype=np.float64)
        shape = (self.num_worlds, self.num_followers, 2)
        if a.shape != shape:
            raise ValueError(f"actions must have shape {shape}, got {a.shape}")
        bad = ~np.isfinite(a) & self.world.alive[..., None]
        if bad.any():
            w, f, _ = np.argwhere(bad)[0]
            raise ValueError(f"action of follower_{f} (world {w}) is not finite: {a[w, f].tolist()}")
        return a

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step every world; returns ``obs (W,F,D), rewards (W,F), ended_now (W,F), truncated (W,)``."""
        a = self.check_actions(actions)
        if self.scenario.actuator_limits:
            a = np.clip(a, -1.0, 1.0)
        a = np.where(self.world.alive[..., None], a, 0.0)
        was_alive = self.world.alive.copy()
        self.last_action = a
        self.world.step(a * self.action_scale)
        ended = self.world.update_terminations()
        obs = self.obs_model.observe()
        sc = self.scenario
        err = np.linalg.norm(self.image_error(), axis=-1)
        cost = np.log1p(err / sc.error_scale) if sc.error_shape == "log" else err
        reward = -cost - sc.effort_weight * np.sum(a * a, axis=-1) - sc.termination_penalty * ended
        if sc.precision_bonus > 0.0:
            reward = reward + sc.precision_bonus * np.exp(-err / sc.error_scale)
        reward = np.where(was_alive, reward, 0.0)
        truncated = self.world.step_count >= sc.num_steps
        self.running &= ~truncated & self.world.alive.any(axis=1)
        return obs, reward, ended, truncated

    def end_episode(self, mask: np.ndarray | None = None) -> None:
        """Mark the episodes of the worlds in ``mask`` (all when None) as finished."""
        self.running[slice(None) if mask is None else np.asarray(mask, dtype=bool)] = False

    def check_running(self) -> None:
        """Raise ``RuntimeError`` if a world's episode has finished (or never started): reset first."""
        if not self.running.all():
            world = "" if self.num_worlds == 1 else f" (world {int(np.argmin(self.running))})"
            raise RuntimeError(f"step() called on a finished episode{world}: call reset() first")

    def image_error(self) -> np.ndarray:
        """True image error of the followed robot, ``(W, F, 2)``."""
        return self.world.followed_pixel() - self.world.desired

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
        unknown = [k for k in keys if k not in INFO_KEYS]
        if unknown:
            raise ValueError(f"unknown info key {unknown[0]!r} (available: {', '.join(INFO_KEYS)})")
        w, F = self.world, self.num_followers
        column = {  # each a list of W * F values, built only when asked for
            "image_error": lambda: np.linalg.norm(self.image_error(), axis=-1).ravel().tolist(),
            "world_error": lambda: w.world_error().ravel().tolist(),
            "pose": lambda: list(w.poses[:, w.follower_index].reshape(-1, 3)),
            "command": lambda: list(w.follower_inputs().reshape(-1, 2)),
            "time": lambda: np.repeat(w.time, F).tolist(),
            "termination_reason": lambda: [_REASON_NAMES[r] for r in w.reason.ravel().tolist()],
        }
        return [dict(zip(keys, values)) for values in zip(*(column[k]() for k in keys))]
