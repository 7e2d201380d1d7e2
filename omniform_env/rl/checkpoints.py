"""Checkpoints of trained policies: save, load, and run one as a harness policy.

A checkpoint folder holds ``model.zip``, ``vecnormalize.pkl`` (when observations
or rewards are normalised) and ``config.yaml``, the resolved training config.
stable-baselines3 is imported inside the functions (extra ``train``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from ..env.batch import TaskSpec
from ..env.parallel import FormationEnv
from ..evaluation.harness import POLICIES
from ..evaluation.harness import make_policy as make_named_policy
from ..extras import require
from ..policies.reference import FeedbackLinearizationPolicy
from .vec_env import make_sb3_vec_env, residual_action

__all__ = ["LinearSchedule", "SB3Policy", "Checkpoint", "save_checkpoint", "load_checkpoint", "checkpoint_policy",
           "checkpoint_env", "make_policy"]


class LinearSchedule:
    """``lr0`` at the start to ``lr1`` at the end of training (SB3 calls it with progress remaining 1 -> 0)."""

    def __init__(self, lr0: float, lr1: float):
        self.lr0, self.lr1 = lr0, lr1

    def __call__(self, progress_remaining: float) -> float:
        return self.lr1 + (self.lr0 - self.lr1) * progress_remaining


class SB3Policy:
    """A stable-baselines3 model as a harness policy, with parameter sharing over the followers.

    Args:
        model: anything with SB3's ``predict(obs (n, D), deterministic=...)``.
        normalizer: a ``VecNormalize`` (its ``normalize_obs`` is applied) or None.
        deterministic: use the mean action (default) rather than a sample.
        reference, residual_scale: for a residual policy, the action is
            ``reference.act(obs) + residual_scale * model's action`` (as in training).

    :meth:`act` maps observations ``(..., D)`` to actions ``(..., 2)``; calling
    the policy on a dict of observations returns the dict of actions.
    """

    def __init__(self, model, normalizer=None, deterministic: bool = True, reference=None,
                 residual_scale: float | None = None):
        if (reference is None) != (residual_scale is None):
            raise ValueError("a residual policy needs both reference and residual_scale")
        self.model = model
        self.normalizer = normalizer
        self.deterministic = deterministic
        self.reference = reference
        self.residual_scale = residual_scale

    def act(self, obs) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32)
        flat = o.reshape(-1, o.shape[-1])
        if self.normalizer is not None:
            flat = self.normalizer.normalize_obs(flat)
        actions, _ = self.model.predict(flat, deterministic=self.deterministic)
        actions = np.asarray(actions, dtype=np.float32).reshape(o.shape[:-1] + (-1,))
        if self.reference is not None:
            actions = residual_action(self.reference, o, actions, self.residual_scale).astype(np.float32)
        return actions

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not observations:
            return {}
        agents = list(observations)
        actions = self.act(np.stack([observations[a] for a in agents]))
        return {a: actions[i] for i, a in enumerate(agents)}


def save_checkpoint(model, venv, cfg: dict, folder: Path, extra: dict | None = None) -> Path:
    """Write ``model.zip``, ``vecnormalize.pkl`` (if any) and the resolved ``config.yaml`` into ``folder``."""
    from stable_baselines3.common.vec_env import VecNormalize

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    model.save(folder / "model.zip")
    if isinstance(venv, VecNormalize):
        venv.save(str(folder / "vecnormalize.pkl"))
    saved = dict(copy.deepcopy(cfg), checkpoint=dict(extra or {}, timesteps=int(model.num_timesteps)))
    (folder / "config.yaml").write_text(yaml.safe_dump(saved, sort_keys=False))
    return folder


@dataclass
class Checkpoint:
    """A loaded checkpoint: the PPO model, its ``VecNormalize`` (or None) and its config."""

    model: Any
    normalizer: Any
    config: dict
    folder: Path


def load_checkpoint(folder: str | Path, device: str = "cpu") -> Checkpoint:
    """Load a checkpoint folder written by :func:`save_checkpoint` (or by :func:`train`: its ``final/``).

    ``folder`` may be a training run's output folder; its ``final`` checkpoint is used.
    """
    require("stable_baselines3", "train")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    folder = Path(folder)
    if not (folder / "model.zip").is_file() and (folder / "final" / "model.zip").is_file():
        folder = folder / "final"
    if not (folder / "model.zip").is_file():
        raise FileNotFoundError(f"no model.zip in {folder}")
    cfg = yaml.safe_load((folder / "config.yaml").read_text())
    # the learning-rate schedule is rebuilt from the config rather than unpickled, so a checkpoint
    # does not depend on the module path its schedule class had when it was saved
    lr = float(cfg.get("ppo", {}).get("learning_rate", 3e-4))
    schedule = LinearSchedule(lr, float(cfg["lr_final"])) if cfg.get("lr_final") is not None else LinearSchedule(lr, lr)
    model = PPO.load(folder / "model.zip", device=device,
                     custom_objects={"learning_rate": schedule, "lr_schedule": schedule})
    normalizer = None
    if (folder / "vecnormalize.pkl").is_file():
        dummy = make_sb3_vec_env(TaskSpec.from_config(cfg), 1)
        normalizer = VecNormalize.load(str(folder / "vecnormalize.pkl"), dummy)
        normalizer.training = False
        normalizer.norm_reward = False
    return Checkpoint(model, normalizer, cfg, folder)


def checkpoint_policy(folder: str | Path | Checkpoint, deterministic: bool = True, env=None) -> SB3Policy:
    """A harness policy (dict of observations -> dict of actions) from a checkpoint.

    A residual checkpoint (config ``residual_scale``) adds its learned action to
    eq. (13)'s, taken with the gains and actuator scale of ``env`` (the environment
    it will run in; default: the checkpoint's training scenario).
    """
    ck = folder if isinstance(folder, Checkpoint) else load_checkpoint(folder)
    reference = None
    if ck.config.get("residual_scale") is not None:
        reference = FeedbackLinearizationPolicy(env if env is not None else checkpoint_env(ck.config))
    return SB3Policy(ck.model, ck.normalizer, deterministic=deterministic, reference=reference,
                     residual_scale=ck.config.get("residual_scale"))


def checkpoint_env(cfg: dict) -> FormationEnv:
    """The evaluation environment of a training config (:meth:`TaskSpec.from_config`)."""
    return FormationEnv(TaskSpec.from_config(cfg))


def make_policy(name: str, env: FormationEnv) -> Callable:
    """A named harness policy (``reference``, ``zero``, ``random``) or a checkpoint folder's policy, for ``env``."""
    if name in POLICIES or not Path(name).is_dir():
        try:
            return make_named_policy(name, env)
        except ValueError:
            raise ValueError(f"unknown policy {name!r} (available: {', '.join(POLICIES)}, "
                             f"or a checkpoint folder)") from None
    return checkpoint_policy(name, env=env)
