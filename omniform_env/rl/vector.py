"""Gymnasium vector environments of the single-agent views, backed by one :class:`FormationBatch` of W worlds.

The entry point of ``gymnasium.make_vec("omniform_env/<Task>-v0", num_envs=W,
vectorization_mode="vector_entry_point", view=...)``: one process steps W worlds on
``(W, F, ...)`` arrays, where ``"sync"`` would build W environments of one world each.
Sub-environment ``i`` is world ``i`` and behaves as the view
(:class:`~omniform_env.rl.views.CentralisedFormationEnv` or
:class:`~omniform_env.rl.views.SingleFollowerEnv`) does alone: same observation, action,
reward, termination and truncation.

**Autoreset** (``metadata["autoreset_mode"]``): ``AutoresetMode.NEXT_STEP`` by default, as
Gymnasium's ``SyncVectorEnv``: the ``step`` after a sub-environment's episode ended returns
its first observation of a new episode (reward 0, not terminated, not truncated) and its
action is ignored. ``autoreset_mode="SameStep"`` (or the enum) resets it within the step
that ended it instead; the last observation is then ``infos["final_obs"][i]`` (an object
array, ``infos["_final_obs"]`` says which) and its info ``infos["final_info"]``.

**Seeding**: ``reset(seed=s)`` seeds world ``i`` with ``s + i``, as ``SyncVectorEnv`` seeds its
sub-environment ``i``; in the ``oracle`` mode ``make_vec(..., "vector_entry_point")`` and
``make_vec(..., "sync")`` give the same episodes, step for step.

**Infos**: numbers only, one entry per sub-environment: ``image_error`` and ``world_error``
``(W, F)``, ``time`` ``(W,)``, ``termination_codes`` ``(W, F)`` (0 while running; names in
:data:`~omniform_env.env.parallel.TERMINATION_NAMES`), each with its ``_key`` mask.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..checks import check_integer, check_real_array, check_reset_options, check_seed
from ..env.batch import TaskSpec
from ..env.parallel import frames_per_second
from ..env.registration import registered_scenario
from ..policies.reference import FeedbackLinearizationPolicy
from .views import VIEWS

__all__ = ["FormationVectorEnv", "registered_vector_view"]


class FormationVectorEnv(VectorEnv):
    """W sub-environments of a single-agent view (``view="centralised"`` or ``"single_follower"``) in one batch.

    Arguments: ``scenario`` (as for :class:`~omniform_env.env.batch.TaskSpec`), ``num_envs``
    (W >= 1), ``view``, ``learner`` (the single-follower view's learning follower),
    ``autoreset_mode`` (``"NextStep"``, the default, or ``"SameStep"``), ``obs_mode`` and
    scenario overrides. Spaces: :attr:`single_observation_space` and
    :attr:`single_action_space` are the view's, the batched ones have a leading ``W``.
    The single-follower view needs a summary-layout mode (the others follow eq. (13)).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, scenario: Any = "random_leader", num_envs: int = 8, *, view: str = "centralised",
                 learner: int = 0, autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 obs_mode: str | None = None, **overrides: Any):
        if not isinstance(view, str) or view not in VIEWS:
            raise ValueError(f"unknown view {view!r} (available: {', '.join(VIEWS)})")
        modes = {m.value: m for m in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)}
        mode = autoreset_mode.value if isinstance(autoreset_mode, AutoresetMode) else autoreset_mode
        if mode not in modes:
            raise ValueError(f"autoreset_mode must be one of {', '.join(modes)}, got {autoreset_mode!r}")
        self.num_envs = check_integer(num_envs, "num_envs", low=1)
        self.batch = TaskSpec.of(scenario, obs_mode, **overrides).batch(self.num_envs)
        self.scenario = self.batch.scenario
        self.view = view
        self.num_followers = self.batch.num_followers
        # the view of one world gives the single spaces and checks learner and obs_mode as the view does
        single = VIEWS[view](self.batch.task, **({} if view == "centralised" else {"learner": learner}))
        self.single_observation_space, self.single_action_space = single.observation_space, single.action_space
        single.close()
        self.learner = None if view == "centralised" else single.learner
        if view == "single_follower":
            if not self.batch.obs_model.summary_layout:
                raise ValueError(f"the single-follower vector env runs eq. (13) for the other followers on the "
                                 f"summary layout: obs_mode {self.batch.obs_mode!r} has none (use view='centralised')")
            self.reference = FeedbackLinearizationPolicy(self.batch)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = dict(self.metadata, autoreset_mode=modes[mode],
                             render_fps=frames_per_second(self.scenario.dt))
        self.render_mode = None
        self._obs = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    @property
    def autoreset_mode(self) -> AutoresetMode:
        return self.metadata["autoreset_mode"]

    # ------------------------------------------------------------------ Gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every sub-environment; ``seed`` (None or an int >= 0) seeds world ``i`` with ``seed + i``."""
        check_reset_options(options)
        seed = check_seed(seed, "seed (one integer: sub-environment i gets seed + i)")
        self._obs = self.batch.reset(seed=seed)
        self._autoreset[:] = False
        return self._view_obs(self._obs), self._infos()

    def step(self, actions):
        """Step every sub-environment with ``actions`` ``(W, *single_action_space.shape)``."""
        if self._obs is None:
            raise RuntimeError("step() called before reset()")
        W, F = self.num_envs, self.num_followers
        a = check_real_array(actions, self.action_space.shape, "actions")
        if self.view == "centralised":
            full = a.reshape(W, F, 2)
        else:
            full = self.reference.act(self._obs).astype(np.float64)
            full[:, self.learner] = a
        restart = self._autoreset.copy()
        full[restart] = 0.0                                  # NEXT_STEP: these worlds' actions are ignored
        obs, reward, ended, truncated = self.batch.step(full, discarded=restart)  # restart: reset below
        if self.view == "centralised":
            reward, terminated = reward.sum(axis=1), ended.any(axis=1)
        else:
            reward, terminated = reward[:, self.learner], ended[:, self.learner]
        reward, truncated = reward.astype(np.float64), truncated.copy()
        over = terminated | truncated
        self.batch.end_episode(over)
        infos: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            if restart.any():
                obs = self.batch.reset(mask=restart, out=obs)
                reward[restart], terminated[restart], truncated[restart] = 0.0, False, False
            self._autoreset = over & ~restart
            self._obs = obs
            infos = self._infos()
        else:
            infos = self._infos()
            view_obs = self._view_obs(obs)
            if over.any():
                final_obs = np.full(W, None, dtype=object)
                final_info = np.full(W, None, dtype=object)
                for i in np.flatnonzero(over):
                    final_obs[i] = _index(view_obs, i)
                    final_info[i] = {k: v[i] for k, v in infos.items() if not k.startswith("_")}
                obs = self.batch.reset(mask=over, out=obs)
                infos = self._infos()
                infos.update(final_obs=final_obs, _final_obs=over.copy(), final_info=final_info,
                             _final_info=over.copy())
            self._obs = obs
        return self._view_obs(obs), reward, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        self._obs = None

    # ------------------------------------------------------------------ views

    def _view_obs(self, obs):
        """The batch's ``(W, F, ...)`` observations as the view's ``(W, ...)``."""
        if isinstance(obs, dict):
            return {k: self._view_obs(v) for k, v in obs.items()}
        if self.view == "single_follower":
            return np.ascontiguousarray(obs[:, self.learner])
        if obs.ndim == 5:                                     # (W, F, C, H, W) images: F C channels
            return np.ascontiguousarray(obs.reshape(obs.shape[0], -1, *obs.shape[3:]))
        return obs.reshape(obs.shape[0], -1).astype(np.float32)

    def _infos(self) -> dict[str, np.ndarray]:
        W, F = self.num_envs, self.num_followers
        records = self.batch.infos(("image_error", "world_error"))
        world = self.batch.world
        out = {"image_error": np.array([r["image_error"] for r in records]).reshape(W, F),
               "world_error": np.array([r["world_error"] for r in records]).reshape(W, F),
               "time": world.time.astype(np.float64).copy(),
               "termination_codes": world.reason.copy()}
        for key in list(out):
            out[f"_{key}"] = np.ones(W, dtype=bool)
        return out


def _index(obs, i: int):
    """Sub-environment ``i``'s entry of a batched view observation (a copy)."""
    if isinstance(obs, dict):
        return {k: v[i].copy() for k, v in obs.items()}
    return obs[i].copy()


def registered_vector_view(task_id: str, num_envs: int = 1, **kwargs: Any) -> FormationVectorEnv:
    """Vector entry point of the Gymnasium ids (:mod:`omniform_env.env.registration`): W worlds of ``task_id``."""
    return FormationVectorEnv(registered_scenario(task_id, kwargs), num_envs, **kwargs)
