"""Single-agent Gymnasium views of a formation task, the entry point of ``gymnasium.make("omniform_env/<Task>-v0")``.

==================================  ==============================================================
View                                What learns
==================================  ==============================================================
:class:`CentralisedFormationEnv`    one Gymnasium agent commands every follower (obs F*D, act 2F)
:class:`SingleFollowerEnv`          one follower learns; the others run the reference, eq. (13)
==================================  ==============================================================
"""

from __future__ import annotations

from typing import Any, Callable

import gymnasium
import numpy as np
from gymnasium import spaces

from ..checks import check_integer, check_real_array, check_seed
from ..env.batch import TaskSpec
from ..env.parallel import frames_per_second
from ..env.registration import registered_scenario
from ..policies.reference import FeedbackLinearizationPolicy
from ..sim.scenario import Scenario

__all__ = ["CentralisedFormationEnv", "SingleFollowerEnv", "single_agent_env", "registered_view", "VIEWS"]


class _SingleAgentView(gymnasium.Env):
    """Common part of the single-agent Gymnasium views (a batch of one world)."""

    metadata = {"render_modes": [], "render_fps": 20}

    def __init__(self, scenario: str | Scenario | dict | TaskSpec = "random_leader", *, obs_mode: str | None = None,
                 render_mode: str | None = None, **overrides: Any):
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} not supported by the single-agent views "
                             f"(render the PettingZoo FormationEnv instead)")
        self.batch = TaskSpec.of(scenario, obs_mode, **overrides).batch(1)
        self.scenario = self.batch.scenario
        self.render_mode = None
        self.num_followers = self.batch.num_followers
        self.metadata = dict(self.metadata, render_fps=frames_per_second(self.scenario.dt))

    def _info(self) -> dict[str, Any]:
        """The batch's records of the followers (:meth:`~omniform_env.env.batch.FormationBatch.infos`) as one dict of ``(F,)`` arrays."""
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
        return self.batch.reset()[0]

    def _action(self, action, shape: tuple[int, ...]) -> np.ndarray:
        return check_real_array(action, shape, "action")

    def _step_batch(self, actions: np.ndarray, terminated: Callable[[np.ndarray], bool]):
        """Step the batch with ``actions`` ``(F, 2)``; the episode ends where ``terminated(ended (F,))``."""
        obs, reward, ended, truncated = self.batch.step(actions[None])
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
        D, F = space.shape[0], self.num_followers
        self.observation_space = spaces.Box(-np.inf, np.inf, (F * D,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2 * F,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs = self._reset_batch(seed)
        return obs.reshape(-1).astype(np.float32), self._info()

    def step(self, action):
        self.batch.check_running()
        a = self._action(action, self.action_space.shape).reshape(self.num_followers, 2)
        obs, reward, terminated, truncated = self._step_batch(a, np.any)
        return obs.reshape(-1).astype(np.float32), float(reward.sum()), terminated, truncated, self._info()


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
        self.reference = FeedbackLinearizationPolicy(self.batch)
        self.observation_space = self.batch.obs_model.space()
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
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
