"""Single-agent Gymnasium views of a formation task, the entry point of ``gymnasium.make("omniform_env/<Task>-v0")``.

==================================  ==============================================================
View                                What learns
==================================  ==============================================================
:class:`CentralisedFormationEnv`    one Gymnasium agent commands every follower (obs F*D, act 2F)
:class:`SingleFollowerEnv`          one follower learns; the others run the reference, eq. (13)
==================================  ==============================================================
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from ..checks import check_integer, check_real_array, check_reset_options, check_seed
from ..env.batch import TaskSpec
from ..env.parallel import frames_per_second
from ..env.registration import registered_scenario
from ..policies.reference import FeedbackLinearizationPolicy
from ..sim.scenario import Scenario

__all__ = ["CentralisedFormationEnv", "SingleFollowerEnv", "single_agent_env", "registered_view", "VIEWS"]


class _SingleAgentView(gymnasium.Env):
    """Common part of the single-agent Gymnasium views (a batch of one world).

    ``render_mode="rgb_array"``: :meth:`render` returns the frame of the PettingZoo
    env's renderer (top-down view, each follower's camera image as an inset), so
    ``gymnasium.wrappers.RecordVideo`` records episodes.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, scenario: str | Scenario | dict | TaskSpec = "random_leader", *, obs_mode: str | None = None,
                 render_mode: str | None = None, **overrides: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} not supported by the single-agent views "
                             f"(available: rgb_array; 'human': render the PettingZoo FormationEnv)")
        self.batch = TaskSpec.of(scenario, obs_mode, **overrides).batch(1)
        self.scenario = self.batch.scenario
        self.render_mode = render_mode
        self.num_followers = self.batch.num_followers
        self.metadata = dict(self.metadata, render_fps=frames_per_second(self.scenario.dt))
        self._renderer = None
        self._trail: list[np.ndarray] = []

    def render(self):
        """The current frame ``(H, W, 3)`` uint8 with ``render_mode="rgb_array"``, else None."""
        if self.render_mode is None:
            return None
        from ..env.rendering import FormationRenderer

        if self._renderer is None:
            self._renderer = FormationRenderer(self.scenario, fps=self.metadata["render_fps"])
        world = self.batch.world
        return self._renderer.draw(world, np.asarray(self._trail or [world.poses[0]]), world.followed_pixel()[0],
                                   obs_model=self.batch.obs_model)

    def close(self):
        self._renderer = None
        super().close()

    def _info(self) -> dict[str, Any]:
        """The batch's records of the followers (:meth:`~omniform_env.env.batch.FormationBatch.infos`) as one
        dict of ``(F,)`` arrays."""
        records = self.batch.infos(("image_error", "world_error", "time", "termination_reason"))
        return {"image_error": np.array([r["image_error"] for r in records]),
                "world_error": np.array([r["world_error"] for r in records]),
                "time": records[0]["time"],
                "termination_reasons": [r["termination_reason"] for r in records]}

    def _reset_batch(self, seed):
        check_seed(seed)
        super().reset(seed=seed)
        # the batch draws from the env's own generator, seeded by gymnasium.Env.reset
        self.batch.use_generator(self.np_random)
        obs = self.batch.reset()[0]
        self._trail = [self.batch.world.poses[0].copy()]
        return obs

    def _action(self, action, shape: tuple[int, ...]) -> np.ndarray:
        return check_real_array(action, shape, "action")

    def _step_batch(self, actions: np.ndarray, terminated: Callable[[np.ndarray], bool]):
        """Step the batch with ``actions`` ``(F, 2)``; the episode ends where ``terminated(ended (F,))``."""
        obs, reward, ended, truncated = self.batch.step(actions[None])
        if self.render_mode is not None:
            self._trail.append(self.batch.world.poses[0].copy())
        done = bool(terminated(ended[0]))
        if done:
            self.batch.end_episode()
        return obs[0], reward[0], done, bool(truncated[0])


class CentralisedFormationEnv(_SingleAgentView):
    """One agent commands every follower: the centralised single-agent view.

    Observation ``Box(-inf, inf, (F * D,), float32)``: the followers' observations
    (see :class:`~omniform_env.env.parallel.FormationEnv`) concatenated in follower order.
    Action ``Box(-1, 1, (2 F,), float32)``: follower ``i``'s normalised
    (v_f, omega_f) at ``[2 i, 2 i + 1]``. Reward: the sum of the followers'
    rewards. Terminated when any follower terminates (reason in
    ``info["termination_reasons"]``); truncated at the scenario's duration.
    """

    def __init__(self, scenario="random_leader", **kwargs):
        super().__init__(scenario, **kwargs)
        space = self.batch.obs_model.space()
        self.observation_space = _joint_space(space, self.num_followers)
        self.action_space = spaces.Box(-1.0, 1.0, (2 * self.num_followers,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_reset_options(options)
        obs = self._reset_batch(seed)
        return _joint_observation(obs), self._info()

    def step(self, action):
        self.batch.check_running()
        a = self._action(action, self.action_space.shape).reshape(self.num_followers, 2)
        obs, reward, terminated, truncated = self._step_batch(a, np.any)
        return _joint_observation(obs), float(reward.sum()), terminated, truncated, self._info()


def _joint_space(space: spaces.Space, F: int) -> spaces.Space:
    """The followers' observation spaces side by side: vectors concatenated, images stacked as channels."""
    if isinstance(space, spaces.Dict):
        return spaces.Dict({k: _joint_space(s, F) for k, s in space.spaces.items()})
    if len(space.shape) == 3:                                   # (C, H, W) images: F C channels
        C, H, W = space.shape
        return spaces.Box(0, 255, (F * C, H, W), space.dtype)
    return spaces.Box(-np.inf, np.inf, (F * space.shape[0],), np.float32)


def _joint_observation(obs):
    """One world's ``(F, ...)`` observations as the centralised agent's (:func:`_joint_space`)."""
    if isinstance(obs, dict):
        return {k: _joint_observation(v) for k, v in obs.items()}
    if obs.ndim == 4:
        return np.ascontiguousarray(obs.reshape(-1, *obs.shape[2:]))
    return obs.reshape(-1).astype(np.float32)


class SingleFollowerEnv(_SingleAgentView):
    """One follower (``learner``) learns; every other follower runs the reference policy, eq. (13).

    Observation: the learner's follower observation ``(D,)``; action ``Box(-1, 1, (2,))``;
    reward: the learner's reward. Terminated when the learner terminates; the
    others, if they terminate, stand still as in the PettingZoo env. Truncated at
    the scenario's duration.
    """

    def __init__(self, scenario="random_leader", *, learner: int = 0, **kwargs):
        super().__init__(scenario, **kwargs)
        self.learner = check_integer(learner, "learner", low=0, high=self.num_followers - 1)
        if not (self.batch.obs_model.summary_layout or self.batch.obs_mode == "features"):
            raise ValueError(f"the single-follower view runs the reference policy, eq. (13), for the other "
                             f"followers: obs_mode {self.batch.obs_mode!r} has no summary or features layout "
                             f"(use view='centralised')")
        self.reference = FeedbackLinearizationPolicy(self.batch)
        self.observation_space = self.batch.obs_model.space()
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_reset_options(options)
        self._obs = self._reset_batch(seed)
        return self._obs[self.learner].copy(), self._info()

    def step(self, action):
        self.batch.check_running()
        a = self.reference.act(self._obs).astype(np.float64)
        a[self.learner] = self._action(action, (2,))
        self._obs, reward, terminated, truncated = self._step_batch(a, lambda ended: ended[self.learner])
        return self._obs[self.learner].copy(), float(reward[self.learner]), terminated, truncated, self._info()


VIEWS = {"centralised": CentralisedFormationEnv, "single_follower": SingleFollowerEnv}


def single_agent_env(scenario: str | Scenario | dict | TaskSpec = "random_leader", view: str = "centralised",
                     **kwargs: Any) -> gymnasium.Env:
    """Entry point of the Gymnasium ids: ``view`` is ``"centralised"`` or ``"single_follower"``."""
    if not isinstance(view, str) or view not in VIEWS:
        raise ValueError(f"unknown view {view!r} (available: {', '.join(VIEWS)})")
    return VIEWS[view](scenario, **kwargs)


def registered_view(task_id: str, **kwargs: Any) -> gymnasium.Env:
    """Entry point of the Gymnasium ids (:mod:`omniform_env.env.registration`): the view of ``task_id``'s scenario."""
    return single_agent_env(registered_scenario(task_id, kwargs), **kwargs)
