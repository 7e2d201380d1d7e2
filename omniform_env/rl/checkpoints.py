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
from gymnasium import spaces

from ..env.batch import TaskSpec
from ..env.parallel import FormationEnv
from ..evaluation.harness import POLICIES
from ..evaluation.harness import make_policy as make_named_policy
from ..extras import require
from ..policies.reference import FeedbackLinearizationPolicy
from ..sim.scenario import read_yaml
from .config import ConfigError, check_train_config
from .vec_env import make_sb3_vec_env, residual_action

__all__ = ["LinearSchedule", "ArrayPolicy", "SB3Policy", "RLlibPolicy", "Checkpoint", "save_checkpoint", "load_checkpoint",
           "load_rllib_checkpoint", "load_any_checkpoint", "is_rllib_checkpoint", "checkpoint_policy",
           "check_observation_size", "checkpoint_env", "make_policy", "RLLIB_MODULE_PATH"]


class LinearSchedule:
    """``lr0`` at the start to ``lr1`` at the end of training (SB3 calls it with progress remaining 1 -> 0)."""

    def __init__(self, lr0: float, lr1: float):
        self.lr0, self.lr1 = lr0, lr1

    def __call__(self, progress_remaining: float) -> float:
        return self.lr1 + (self.lr0 - self.lr1) * progress_remaining


class ArrayPolicy:
    """A harness policy from :meth:`act` (observations ``(n, D)`` -> actions ``(n, 2)``), shared by every follower."""

    def act(self, obs) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not observations:
            return {}
        agents = list(observations)
        actions = self.act(np.stack([observations[a] for a in agents]))
        return {a: actions[i] for i, a in enumerate(agents)}


class SB3Policy(ArrayPolicy):
    """A stable-baselines3 model as a harness policy, with parameter sharing over the followers.

    Args:
        model: anything with SB3's ``predict(obs (n, D), deterministic=...)``.
        normalizer: a ``VecNormalize`` (its ``normalize_obs`` is applied) or None.
        deterministic: use the mean action (default) rather than a sample.
        reference, residual_scale: for a residual policy, the action is
            ``reference.act(obs) + residual_scale * model's action`` (as in training). A
            reference on ``features`` observations runs the perception pipeline, whose
            trackers keep state: called on a dict, its rows stay fixed per follower for the
            episode, and :meth:`reset` (called by the harness) clears them.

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

    def reset(self) -> None:
        """Start of an episode (the harness calls it): a features reference forgets its trackers."""
        if self.reference is not None and hasattr(self.reference, "reset"):
            self.reference.reset()

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        features = getattr(self.reference, "features", None)
        if features is None or not observations:
            return super().__call__(observations)
        # a features reference keeps one tracker row per follower for the whole episode, as the
        # reference policy alone does (FeedbackLinearizationPolicy.__call__), even as followers finish
        agents = list(observations)
        full, rows = features.rows(agents, np.stack([observations[a] for a in agents]))
        actions = self.act(full)
        return {a: actions[r] for a, r in zip(agents, rows)}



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
    """A loaded checkpoint: the model, its ``VecNormalize`` (or None), its config and its kind.

    ``kind`` is ``"ppo"`` (stable-baselines3: ``model`` is the ``PPO``) or ``"rllib"``
    (``model`` is the shared policy's RLlib ``RLModule``; no normaliser).
    """

    model: Any
    normalizer: Any
    config: dict
    folder: Path
    kind: str = "ppo"


class RLlibPolicy(ArrayPolicy):
    """An RLlib ``RLModule`` (the shared policy of ``baselines/train_rllib.py``) as a harness policy.

    :meth:`act` runs ``forward_inference`` on observations ``(..., D)`` and takes the
    action distribution's deterministic action (its mean; a sample when
    ``deterministic`` is False), clipped to the action box [-1, 1] as RLlib's
    action unsquashing does for ``Box(-1, 1)``.
    """

    def __init__(self, module, deterministic: bool = True):
        self.module = module
        self.deterministic = deterministic

    def act(self, obs) -> np.ndarray:
        import torch

        o = np.asarray(obs, dtype=np.float32)
        flat = torch.as_tensor(o.reshape(-1, o.shape[-1]))
        with torch.no_grad():
            out = self.module.forward_inference({"obs": flat})
        dist = self.module.get_inference_action_dist_cls().from_logits(out["action_dist_inputs"])
        if self.deterministic:
            dist = dist.to_deterministic()
        actions = np.asarray(dist.sample().detach().cpu().numpy(), dtype=np.float32)
        return np.clip(actions, -1.0, 1.0).reshape(o.shape[:-1] + (-1,))



RLLIB_MODULE_PATH = ("learner_group", "learner", "rl_module")
"""Where an RLlib (new API stack) algorithm checkpoint keeps its RLModules, one folder per policy id."""


def is_rllib_checkpoint(folder: str | Path) -> bool:
    """Whether ``folder`` is a run of ``baselines/train_rllib.py`` (its config says ``framework: rllib``)
    or an RLlib algorithm checkpoint itself."""
    folder = Path(folder)
    if (folder / Path(*RLLIB_MODULE_PATH)).is_dir():
        return True
    if not (folder / "config.yaml").is_file() or (folder / "model.zip").is_file():
        return False
    try:
        cfg = read_yaml(folder / "config.yaml", ConfigError)
    except ConfigError:
        return False
    return isinstance(cfg, dict) and cfg.get("framework") == "rllib"


def load_rllib_checkpoint(folder: str | Path) -> Checkpoint:
    """Load the shared policy of a ``baselines/train_rllib.py`` run (extra ``rllib``, ray in its own environment).

    ``folder`` is the run's ``--out`` (its ``config.yaml`` names the checkpoint
    folder and the policy id) or the checkpoint folder inside it.
    """
    folder = Path(folder)
    run_dir = folder if (folder / "config.yaml").is_file() else folder.parent
    if not (run_dir / "config.yaml").is_file():
        raise ConfigError(f"no config.yaml beside the RLlib checkpoint {folder} (train_rllib.py writes it)")
    cfg = read_yaml(run_dir / "config.yaml", ConfigError)
    if not isinstance(cfg, dict) or "scenario" not in cfg:
        raise ConfigError(f"{run_dir / 'config.yaml'}: an RLlib run config needs a 'scenario' key")
    checkpoint = folder if (folder / Path(*RLLIB_MODULE_PATH)).is_dir() else run_dir / cfg.get("checkpoint", "checkpoint")
    module_dir = checkpoint / Path(*RLLIB_MODULE_PATH) / str(cfg.get("policy_id", "shared"))
    if not module_dir.is_dir():
        raise FileNotFoundError(f"no RLModule of policy {cfg.get('policy_id', 'shared')!r} in {checkpoint} "
                                f"(expected {module_dir})")
    require("ray.rllib", "rllib")
    from ray.rllib.core.rl_module.rl_module import RLModule

    try:
        module = RLModule.from_checkpoint(str(module_dir))
    except Exception as exc:  # ray raises its own kinds on a bad or incompatible checkpoint
        raise ConfigError(f"{module_dir} is not a loadable RLlib RLModule: {type(exc).__name__}: {exc}") from None
    return Checkpoint(module, None, cfg, checkpoint, kind="rllib")


def load_any_checkpoint(folder: str | Path, device: str = "cpu") -> Checkpoint:
    """A PPO checkpoint (:func:`load_checkpoint`) or an RLlib one (:func:`load_rllib_checkpoint`), by its files."""
    if is_rllib_checkpoint(folder):
        return load_rllib_checkpoint(folder)
    return load_checkpoint(folder, device)


def load_checkpoint(folder: str | Path, device: str = "cpu") -> Checkpoint:
    """Load a checkpoint folder written by :func:`save_checkpoint` (or by :func:`train`: its ``final/``).

    ``folder`` may be a training run's output folder; its ``final`` checkpoint is used.
    Refused with :class:`~omniform_env.rl.config.ConfigError` naming the file: a missing
    or corrupt ``model.zip`` or ``config.yaml``, a config without ``scenario`` or with a
    bad key, a corrupt ``vecnormalize.pkl``, and a config that normalised observations
    (``normalize.obs: true``) without its ``vecnormalize.pkl`` (the policy would see
    raw observations it was never trained on).
    """
    require("stable_baselines3", "train")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"checkpoint folder not found: {folder}")
    if not (folder / "model.zip").is_file() and (folder / "final" / "model.zip").is_file():
        folder = folder / "final"
    if not (folder / "model.zip").is_file():
        raise FileNotFoundError(f"no model.zip in {folder} (a checkpoint folder holds model.zip and config.yaml)")
    if not (folder / "config.yaml").is_file():
        raise ConfigError(f"no config.yaml in {folder}: a checkpoint needs the config it was trained with")
    cfg = read_yaml(folder / "config.yaml", ConfigError)
    try:
        check_train_config(cfg, checkpoint=True)
    except ConfigError as exc:
        raise ConfigError(f"{folder / 'config.yaml'}: {exc}") from None
    normalized_obs = bool((cfg.get("normalize") or {}).get("obs"))
    if normalized_obs and not (folder / "vecnormalize.pkl").is_file():
        raise ConfigError(f"{folder} has no vecnormalize.pkl, but its config.yaml says normalize.obs: true: "
                          f"the policy expects normalised observations (copy vecnormalize.pkl beside model.zip)")
    # the learning-rate schedule is rebuilt from the config rather than unpickled, so a checkpoint
    # does not depend on the module path its schedule class had when it was saved
    lr = float((cfg.get("ppo") or {}).get("learning_rate", 3e-4))
    schedule = LinearSchedule(lr, float(cfg["lr_final"])) if cfg.get("lr_final") is not None else LinearSchedule(lr, lr)
    try:
        model = PPO.load(folder / "model.zip", device=device,
                         custom_objects={"learning_rate": schedule, "lr_schedule": schedule})
    except Exception as exc:  # zipfile, pickle, torch and SB3 each raise their own kinds on a bad file
        raise ConfigError(f"{folder / 'model.zip'} is not a loadable stable-baselines3 PPO model: "
                          f"{type(exc).__name__}: {exc}") from None
    normalizer = None
    if (folder / "vecnormalize.pkl").is_file():
        dummy = make_sb3_vec_env(TaskSpec.from_config(cfg), 1)
        try:
            normalizer = VecNormalize.load(str(folder / "vecnormalize.pkl"), dummy)
        except Exception as exc:  # pickle raises many kinds on a corrupt file
            raise ConfigError(f"{folder / 'vecnormalize.pkl'} is not a VecNormalize save: "
                              f"{type(exc).__name__}: {exc}") from None
        normalizer.training = False
        normalizer.norm_reward = False
    ck = Checkpoint(model, normalizer, cfg, folder)
    check_observation_size(ck, TaskSpec.from_config(cfg).batch(1).obs_model.space(), "its own config")
    return ck


def check_observation_size(ck: Checkpoint, space, where: str) -> None:
    """Refuse to run checkpoint ``ck`` on observations of ``space`` if it was trained on other ones.

    ``space``: the environment's observation space. Vectors must have the trained
    size, images and dicts the trained shape, dtype and keys.
    """
    trained = ck.model.observation_space
    mode = ck.config.get("obs_mode") or TaskSpec.from_config(ck.config).obs_mode
    where_cfg = "" if ck.kind == "ppo" else " (RLlib)"
    if _layout(trained) != _layout(space):
        raise ConfigError(f"checkpoint {ck.folder}{where_cfg} was trained on obs_mode {mode!r} observations of "
                          f"{_shown_layout(trained)}, but {where} gives {_shown_layout(space)}: evaluate it with "
                          f"--obs-mode {mode} (or the same sensor settings)")
    norm = ck.normalizer
    rms = getattr(norm, "obs_rms", None) if norm is not None else None
    if isinstance(rms, dict) or rms is None or not isinstance(space, spaces.Box):
        return
    if rms.mean.shape != space.shape:
        raise ConfigError(f"{ck.folder / 'vecnormalize.pkl'} normalises observations of shape "
                          f"{rms.mean.shape}, but {where} gives shape {space.shape}")


def _layout(space):
    """What must match between a checkpoint's observation space and an environment's: shapes, and dtypes of images."""
    if isinstance(space, spaces.Dict):
        return tuple((k, _layout(v)) for k, v in space.spaces.items())
    return (tuple(space.shape), "uint8") if space.dtype == np.uint8 else (tuple(space.shape),)


def _shown_layout(space) -> str:
    if isinstance(space, spaces.Dict):
        return "{" + ", ".join(f"{k}: {_shown_layout(v)}" for k, v in space.spaces.items()) + "}"
    return f"shape {tuple(space.shape)}" + (" uint8" if space.dtype == np.uint8 else "")


def checkpoint_policy(folder: str | Path | Checkpoint, deterministic: bool = True, env=None):
    """A harness policy (dict of observations -> dict of actions) from a PPO or RLlib checkpoint.

    A residual checkpoint (config ``residual_scale``) adds its learned action to
    eq. (13)'s, taken with the gains and actuator scale of ``env`` (the environment
    it will run in; default: the checkpoint's training scenario). With ``env`` the
    observation size is checked first (:func:`check_observation_size`).
    """
    ck = folder if isinstance(folder, Checkpoint) else load_any_checkpoint(folder)
    if env is not None:  # a FormationEnv, or a FormationBatch
        space = env.batch.obs_model.space() if hasattr(env, "batch") else env.obs_model.space()
        check_observation_size(ck, space, f"the environment ({env.scenario.name}, obs_mode {env.obs_mode!r})")
    if ck.kind == "rllib":
        return RLlibPolicy(ck.model, deterministic=deterministic)
    reference = None
    if ck.config.get("residual_scale") is not None:
        reference = FeedbackLinearizationPolicy(env if env is not None else checkpoint_env(ck.config))
    return SB3Policy(ck.model, ck.normalizer, deterministic=deterministic, reference=reference,
                     residual_scale=ck.config.get("residual_scale"))


def checkpoint_env(cfg: dict) -> FormationEnv:
    """The evaluation environment of a training config (:meth:`TaskSpec.from_config`)."""
    return FormationEnv(TaskSpec.from_config(cfg))


def make_policy(name: str, env: FormationEnv) -> Callable:
    """A named harness policy (``reference``, ``zero``, ``random``) or a checkpoint folder's (PPO or RLlib), for ``env``."""
    if name in POLICIES or not Path(name).is_dir():
        try:
            return make_named_policy(name, env)
        except ValueError:
            raise ValueError(f"unknown policy {name!r} (available: {', '.join(POLICIES)}, "
                             f"or a checkpoint folder)") from None
    return checkpoint_policy(name, env=env)
