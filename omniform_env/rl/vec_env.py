"""A stable-baselines3 ``VecEnv`` over a :class:`~omniform_env.env.batch.FormationBatch`, with parameter sharing.

**Dead follower slots.** A VecEnv slot must return an observation and a reward
on every step, so a follower that has terminated while its world runs on would
feed PPO transitions in which its action does nothing (SuperSuit's
"black death": zero observations, zero rewards). Those are not experience of the
task. Here, instead, *a world ends as soon as any of its followers terminates*:
the terminated slot is ``done`` (a true termination, penalty included), every
surviving slot of that world is ``done`` as a truncation
(``infos["TimeLimit.truncated"] = True`` with its ``terminal_observation``, so
SB3 bootstraps its value), and the world is reset. Every transition PPO sees was
produced by a live follower. The cost: survivors' episodes are cut short, which
the bootstrap makes unbiased for the value target; states where a neighbour has
already died are never trained on (the evaluation harness still runs them).

stable-baselines3 is imported on first use of :class:`SB3VecEnv` (extra ``train``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from ..checks import check_real, check_real_array, check_seed, shown
from ..env.batch import FormationBatch, TaskSpec
from ..extras import require
from ..policies.reference import FeedbackLinearizationPolicy
from ..sim.scenario import Scenario
from .memory import make_memory

__all__ = ["SB3VecEnv", "make_sb3_vec_env", "residual_action"]  # noqa: F822 (SB3VecEnv: module __getattr__)


def residual_action(reference: FeedbackLinearizationPolicy, obs: np.ndarray, actions: np.ndarray,
                    scale: float) -> np.ndarray:
    """Residual policy action: eq. (13)'s normalised action plus ``scale`` times the learned one."""
    return reference.act(obs).astype(np.float64) + scale * np.asarray(actions, dtype=np.float64)


def make_sb3_vec_env(scenario: str | Scenario | dict | TaskSpec | FormationBatch = "random_leader",
                     num_worlds: int | None = None, obs_mode: str | None = None, **overrides: Any):
    """An :class:`SB3VecEnv` over ``num_worlds`` worlds (``num_worlds * F`` slots); arguments as for SB3VecEnv."""
    return __getattr__("SB3VecEnv")(scenario, num_worlds, obs_mode, **overrides)


_LAZY: dict[str, type] = {}


def __getattr__(name: str):
    """``SB3VecEnv`` subclasses SB3's ``VecEnv``; it is built on first access (SB3 is optional)."""
    if name != "SB3VecEnv":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    if name not in _LAZY:
        require("stable_baselines3", "train")
        from stable_baselines3.common.vec_env import VecEnv

        _LAZY[name] = type("SB3VecEnv", (_SB3VecEnvBody, VecEnv),
                           {"__doc__": _SB3VecEnvBody.__doc__, "__module__": __name__, "__qualname__": "SB3VecEnv"})
    return _LAZY[name]


class _SB3VecEnvBody:
    """A stable-baselines3 ``VecEnv`` over a :class:`FormationBatch`, with parameter sharing.

    ``num_worlds``: worlds of the batch made from ``scenario`` (default 8); with a
    :class:`FormationBatch` the batch's own (another number is refused). ``step`` before
    ``reset`` raises ``RuntimeError``.

    Slot ``k`` is follower ``k % F`` of world ``k // F``; every slot has the
    follower's observation space and ``Box(-1, 1, (2,))``. A world is reset
    automatically when it truncates or when any of its followers terminates (see
    the module docstring for why), and its slots' ``infos`` then hold
    ``terminal_observation`` (and ``TimeLimit.truncated`` for truncations), plus
    SB3's ``episode`` record ``{"r", "l", "t"}`` per slot.

    Memory: with ``memory`` (a ``memory`` config block, :mod:`omniform_env.rl.memory`), the
    slots' observations pass through it (frame stacking or the Kalman filter, one row per
    slot, reset when the slot's world restarts) and the observation space is the memory's;
    terminal observations are the memory's too.

    Residual learning: with ``residual_scale`` set, the action applied to follower
    i is ``a_ref + residual_scale * a_i``, ``a_ref`` the reference policy's (eq. 13)
    on the same observation, so an agent that outputs zeros is the reference.

    Seeding: ``seed(s)`` (what ``PPO(..., seed=s)`` calls) or ``reset(seed=s)``
    reseed the batch's generator; every later autoreset draws from it, so a run
    is a function of ``s``. ``infos`` also carry the ground-truth
    ``image_error`` and ``termination_reason`` of each slot (never observed).
    """

    def __init__(self, scenario: str | Scenario | dict | TaskSpec | FormationBatch = "random_leader",
                 num_worlds: int | None = None, obs_mode: str | None = None, residual_scale: float | None = None,
                 memory: dict | None = None, **overrides: Any):
        if residual_scale is not None:
            residual_scale = check_real(residual_scale, "residual_scale (None or a number)", low=0.0, low_open=True)
        if isinstance(scenario, FormationBatch):
            if overrides or obs_mode is not None:
                raise ValueError("pass overrides and obs_mode to the FormationBatch, not to SB3VecEnv")
            if num_worlds is not None and num_worlds != scenario.num_worlds:
                raise ValueError(f"num_worlds={shown(num_worlds)} beside a FormationBatch of {scenario.num_worlds} "
                                 f"worlds: the batch sets the number of worlds (leave num_worlds out)")
            batch = scenario
        else:
            batch = TaskSpec.of(scenario, obs_mode, **overrides).batch(8 if num_worlds is None else num_worlds)
        self.batch = batch
        self.num_worlds, self.num_followers = W, F = batch.num_worlds, batch.num_followers
        self.render_mode = None
        space = batch.obs_model.space()
        self.memory = make_memory(memory, batch, space, batch.obs_mode)   # None: the observations as they are
        if self.memory is not None:
            space = self.memory.observation_space
        super().__init__(W * F, space, spaces.Box(-1.0, 1.0, (2,), np.float32))
        self._actions = np.zeros((W, F, 2))
        self._ep_return = np.zeros((W, F))
        self._ep_length = np.zeros(W, dtype=np.int64)
        self._pending_seed: int | None = None
        # residual learning: the applied action is eq. (13)'s plus residual_scale * the agent's
        self.residual_scale = None if residual_scale is None else float(residual_scale)
        self.reference = FeedbackLinearizationPolicy(batch) if residual_scale is not None else None
        self._obs = None                                              # the batch's last observations
        self._base_obs = None                         # the filter memory's last output (a residual's base reads it)

    # ------------------------------------------------------------------ VecEnv API

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next :meth:`reset` (SB3 calls this from ``PPO(seed=...)``)."""
        self._pending_seed = check_seed(seed)
        return [self._pending_seed] * self.num_envs

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Reset every world; observations ``(W * F, D)``."""
        if seed is not None:
            self.seed(seed)
        seed, self._pending_seed = self._pending_seed, None
        obs = self._obs = self.batch.reset(seed=seed)
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        if self.memory is not None:
            self.memory.reset()
        return self._remember(self._flat(obs))

    def step_async(self, actions: np.ndarray) -> None:
        if self._obs is None:
            raise RuntimeError("SB3VecEnv.step() called before reset(): reset it first")
        a = check_real_array(actions, (self.num_envs, 2), "actions (one row per slot)")
        self._actions = a.reshape(self.num_worlds, self.num_followers, 2)
        if self.reference is not None:  # eq. (13) on what the policy reads when the memory is the filter
            base = self._obs if self._base_obs is None else self._base_obs.reshape(self._obs.shape[:2] + (-1,))
            self._actions = residual_action(self.reference, base, self._actions, self.residual_scale)

    def step_wait(self):
        b = self.batch
        obs, reward, ended, truncated = b.step(self._actions)
        self._ep_return += reward
        self._ep_length += 1
        world_done = truncated | ended.any(axis=1)  # a termination ends the world: no dead slots
        done = np.repeat(world_done, self.num_followers)
        flat_obs = self._remember(self._flat(obs))
        infos = b.infos(("image_error", "termination_reason"))  # slot k is record k
        ended_flat, returns = ended.reshape(-1), self._ep_return.reshape(-1)
        for k in np.flatnonzero(done):
            infos[k]["terminal_observation"] = _slot(flat_obs, k)
            infos[k]["TimeLimit.truncated"] = not bool(ended_flat[k])
            infos[k]["episode"] = {"r": float(returns[k]), "l": int(self._ep_length[k // self.num_followers]),
                                   "t": 0.0}
        self._obs = obs
        if world_done.any():                        # the terminal observations are copies: obs is updated in place
            self._obs = b.reset(mask=world_done, out=obs)
            if self.memory is None:
                flat_obs = self._flat(self._obs)
            else:                                   # the restarted slots' memory starts again
                self.memory.reset(done)
                flat_obs = self._remember(self._flat(self._obs), done)
            self._ep_return[world_done] = 0.0
            self._ep_length[world_done] = 0
        return flat_obs, reward.reshape(-1).astype(np.float32), done, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"SB3VecEnv slots share one batch: cannot set {attr_name!r} per slot")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"SB3VecEnv slots share one batch: no per-slot method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def get_images(self):
        raise NotImplementedError("SB3VecEnv does not render; use FormationEnv(render_mode=...)")

    # ------------------------------------------------------------------ helpers

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def _remember(self, flat, rows=None):
        """Slots' observations through the memory (``rows``: the slots that step), or as they are without one."""
        if self.memory is None:
            return flat
        out = self.memory.step(flat, rows)
        if getattr(self.memory, "reference_reads", False):
            self._base_obs = out
        return out

    def _flat(self, obs):
        """``(W, F, ...)`` observations as SB3's ``(W F, ...)``: float32 vectors; images keep their uint8 and shape.

        Dict observations (``obs_mode="image"`` with its header) become a dict of such arrays.
        """
        if isinstance(obs, dict):
            return {key: self._flat(value) for key, value in obs.items()}
        if obs.dtype == np.uint8:
            return np.ascontiguousarray(obs.reshape((self.num_envs,) + obs.shape[2:]))
        return np.ascontiguousarray(obs.reshape(self.num_envs, -1), dtype=np.float32)


def _slot(obs, k: int):
    """Slot ``k``'s own copy of SB3-layout observations (an array or a dict of arrays)."""
    return {key: value[k].copy() for key, value in obs.items()} if isinstance(obs, dict) else obs[k].copy()
