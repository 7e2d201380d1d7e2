"""A batched TorchRL environment over a :class:`~omniform_env.env.batch.FormationBatch`: W worlds, one process.

The way VMAS offers ``VmasEnv``: tensors in and out, batch size ``(W,)``, the followers
in one group ``"agents"`` of shape ``(W, F)``, so TorchRL's multi-agent modules
(``MultiAgentMLP``), its PPO loss and GAE run on it as on VMAS. Keys:

==================================  ==================  ==========================================
key                                 shape, dtype        what
==================================  ==================  ==========================================
``("agents", "observation")``       (W, F, D) float32   each follower's observation (``obs_mode``)
``("agents", "action")``            (W, F, 2) float32   normalised (v_f, omega_f), ``Bounded(-1, 1)``
``("agents", "reward")``            (W, F, 1) float32   the follower's reward (:class:`FormationBatch`)
``("agents", "image_error")``       (W, F, 1) float32   true image error ||e||, ground truth (logging)
``("agents", "done" | ...)``        (W, F, 1) bool      ``done``, ``terminated``, ``truncated`` per follower
``"state"``                         (W, 7 N + 1) fp32   :meth:`FormationBatch.state`, for a centralised critic
``"done"``, ``"terminated"``, ...   (W, 1) bool         the world's episode
==================================  ==================  ==========================================

**Episodes**: as in :mod:`omniform_env.rl.vec_env`, a world's episode ends as soon as
one of its followers terminates (that follower ``terminated``, the others ``truncated``,
so GAE bootstraps their values) or at the scenario's duration (all ``truncated``): every
transition a learner sees was made by a live follower. Ended worlds are reset by the
collector (``"_reset"`` of shape ``(W, 1)`` or ``(W, F, 1)``; a world resets when any
entry of it is set).

**Seeding**: ``set_seed(s)`` seeds world ``i`` with ``s + i`` (:meth:`FormationBatch.seed`);
later resets of a world draw from its own generator.

torchrl is imported on first use of :class:`FormationTorchEnv` (extra ``torchrl``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from ..checks import check_integer
from ..extras import require
from .batch import FormationBatch, TaskSpec

__all__ = ["FormationTorchEnv", "make_torchrl_env"]  # noqa: F822 (FormationTorchEnv: module __getattr__)

GROUP = "agents"
"""The name of the followers' group in every tensordict."""


def make_torchrl_env(scenario: Any = "random_leader", num_worlds: int = 32, obs_mode: str | None = None,
                     **overrides: Any):
    """A :class:`FormationTorchEnv` of ``num_worlds`` worlds of ``scenario`` (name, path, mapping, TaskSpec)."""
    return __getattr__("FormationTorchEnv")(scenario, num_worlds, obs_mode, **overrides)


_LAZY: dict[str, type] = {}


def __getattr__(name: str):
    """``FormationTorchEnv`` subclasses TorchRL's ``EnvBase``; it is built on first access (torchrl is optional)."""
    if name != "FormationTorchEnv":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    require("torchrl", "torchrl")                  # every time: a missing torchrl names the extra
    if name not in _LAZY:
        from torchrl.envs import EnvBase

        _LAZY[name] = type("FormationTorchEnv", (_FormationTorchEnvBody, EnvBase),
                           {"__doc__": _FormationTorchEnvBody.__doc__, "__module__": __name__,
                            "__qualname__": "FormationTorchEnv"})
    return _LAZY[name]


class _FormationTorchEnvBody:
    """TorchRL ``EnvBase`` over a :class:`FormationBatch` of ``num_worlds`` worlds (keys: module docstring).

    ``FormationTorchEnv(scenario="random_leader", num_worlds=32, obs_mode=None, **overrides)``;
    ``scenario`` as for :class:`~omniform_env.env.batch.TaskSpec`. Observation modes with a
    flat ``(D,)`` observation only (``oracle``, ``features``, ``segmented``,
    ``image_segmented``); the ``image`` mode raises ``ValueError``. CPU tensors.
    """

    batch_locked = True

    def __init__(self, scenario: Any = "random_leader", num_worlds: int = 32, obs_mode: str | None = None,
                 **overrides: Any):
        import torch
        from torchrl.data import Bounded, Categorical, Composite, Unbounded

        num_worlds = check_integer(num_worlds, "num_worlds", low=1)
        task = TaskSpec.of(scenario, obs_mode, **overrides)
        batch = FormationBatch(task, num_worlds)
        space = batch.obs_model.space()
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"FormationTorchEnv takes observation modes with a flat (D,) observation; obs_mode "
                             f"{batch.obs_mode!r} gives {space} (use the PettingZoo env through PettingZooWrapper)")
        super().__init__(batch_size=torch.Size([num_worlds]), device="cpu")
        self.batch = batch
        self.scenario = batch.scenario
        W, F, D = num_worlds, batch.num_followers, space.shape[0]
        self.num_worlds, self.num_followers = W, F
        self.agent_names = [f.name for f in self.scenario.followers]
        group = (W, F)
        self.observation_spec = Composite({
            GROUP: Composite({"observation": Unbounded((*group, D), dtype=torch.float32),
                              "image_error": Unbounded((*group, 1), dtype=torch.float32)}, shape=group),
            "state": Unbounded((W, batch.state_space.shape[0]), dtype=torch.float32),
        }, shape=(W,))
        self.action_spec = Composite({GROUP: Composite({"action": Bounded(-1.0, 1.0, (*group, 2),
                                                                          dtype=torch.float32)}, shape=group)},
                                     shape=(W,))
        self.reward_spec = Composite({GROUP: Composite({"reward": Unbounded((*group, 1), dtype=torch.float32)},
                                                       shape=group)}, shape=(W,))
        flags = ("done", "terminated", "truncated")
        self.done_spec = Composite({
            **{k: Categorical(2, (W, 1), dtype=torch.bool) for k in flags},
            GROUP: Composite({k: Categorical(2, (*group, 1), dtype=torch.bool) for k in flags}, shape=group),
        }, shape=(W,))
        self._obs: np.ndarray | None = None

    # ------------------------------------------------------------------ TorchRL hooks

    def _set_seed(self, seed: int | None):
        self.batch.seed(seed)
        return None if seed is None else seed + self.num_worlds

    def _reset(self, tensordict=None, **kwargs):
        mask = None
        if tensordict is not None and self._obs is not None:
            mask = self._reset_mask(tensordict)
        if mask is None or self._obs is None:
            self._obs = self.batch.reset()
        elif mask.any():
            self._obs = self.batch.reset(mask=mask)
        W, F = self.num_worlds, self.num_followers
        no = np.zeros((W, F), dtype=bool)
        return self._tensordict(self._obs, None, no, no, np.zeros(W, dtype=bool))

    def _reset_mask(self, tensordict) -> np.ndarray | None:
        """The worlds a ``"_reset"`` entry (root ``(W, 1)`` or the group's ``(W, F, 1)``) asks to reset."""
        mask = None
        for key in ("_reset", (GROUP, "_reset")):
            value = tensordict.get(key, None)
            if value is not None:
                m = value.reshape(self.num_worlds, -1).any(-1).numpy()
                mask = m if mask is None else mask | m
        return mask

    def _step(self, tensordict):
        action = tensordict.get((GROUP, "action")).detach().to("cpu").numpy().astype(np.float64)
        obs, reward, ended, truncated = self.batch.step(action)
        world_over = ended.any(axis=1) | truncated
        self.batch.end_episode(world_over)
        self._obs = obs
        return self._tensordict(obs, reward, ended, world_over[:, None] & ~ended, world_over)

    def _tensordict(self, obs, reward, terminated, truncated, done):
        """The tensordict of one reset or step: observations, state, reward (if any) and done flags."""
        import torch
        from tensordict import TensorDict

        W, F = self.num_worlds, self.num_followers
        error = np.sqrt((self.batch.image_error() ** 2).sum(-1))[..., None]
        agents = {"observation": torch.as_tensor(np.asarray(obs, dtype=np.float32)),
                  "image_error": torch.as_tensor(error.astype(np.float32)),
                  "terminated": torch.as_tensor(terminated[..., None]),
                  "truncated": torch.as_tensor(truncated[..., None]),
                  "done": torch.as_tensor((terminated | truncated)[..., None])}
        if reward is not None:
            agents["reward"] = torch.as_tensor(np.asarray(reward, dtype=np.float32)[..., None])
        root_term = terminated.any(axis=1)[:, None]
        out = {GROUP: TensorDict(agents, batch_size=(W, F)),
               "state": torch.as_tensor(self.batch.state()),
               "done": torch.as_tensor(done[:, None]),
               "terminated": torch.as_tensor(root_term),
               "truncated": torch.as_tensor(done[:, None] & ~root_term)}
        return TensorDict(out, batch_size=(W,))
