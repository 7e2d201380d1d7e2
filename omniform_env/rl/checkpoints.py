"""Checkpoints of trained policies: save, load, and run one as a harness policy.

A checkpoint folder holds ``policy.pt`` (the policy's weights, read with
``torch.load(weights_only=True)``), ``normalizer.npz`` (the observation statistics,
when training normalised), ``config.yaml`` (the resolved training config) and
``manifest.json`` (the SHA-256 of each file and what the policy was trained for).
Nothing in it is unpickled. stable-baselines3's own pickle folders (``model.zip``,
``vecnormalize.pkl``) load only with ``trust_pickle=True`` (``--trust-pickle``), and
:func:`convert_checkpoint` rewrites one in the safe format. The shipped policies
(``baselines/pretrained``, installed as ``omniform_env/pretrained``) are found by name
(:func:`shipped_policies`, :func:`resolve_checkpoint`). stable-baselines3 is imported
inside the functions (extra ``train``).
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import os
import shutil
import uuid
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from gymnasium import spaces

from ..checks import shown
from ..env.batch import TaskSpec
from ..env.parallel import FormationEnv
from ..evaluation.harness import POLICIES
from ..evaluation.harness import make_policy as make_named_policy
from ..extras import one_torch_thread, require
from ..policies.reference import FeedbackLinearizationPolicy
from ..policies.rows import fixed_rows
from ..sim.scenario import read_yaml
from ..vision.config import SensorConfig
from .config import ConfigError, algorithm_classes, check_train_config
from .extractors import extractor_policy_kwargs
from .memory import check_memory_config, make_memory, memory_space
from .shipped import PRETRAINED_DIR, shipped_dir
from .vec_env import make_sb3_vec_env, residual_action

__all__ = ["LinearSchedule", "ArrayPolicy", "SB3Policy", "sb3_policy", "RLlibPolicy", "Checkpoint", "PolicyModel",
           "PickleCheckpointWarning", "save_checkpoint", "load_checkpoint", "convert_checkpoint",
           "load_rllib_checkpoint", "load_any_checkpoint", "is_rllib_checkpoint", "checkpoint_policy",
           "check_observation_size", "checkpoint_env", "make_policy", "policy_kwargs", "shipped_policies",
           "resolve_checkpoint", "shipped_dir", "PRETRAINED_DIR", "RLLIB_MODULE_PATH"]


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
        first = observations[agents[0]]
        if isinstance(first, dict):              # obs_mode image: {"image", "header"} per follower, stacked by key
            stacked = {key: np.stack([observations[a][key] for a in agents]) for key in first}
            actions = self.act(stacked)
        else:
            actions = self.act(np.stack([observations[a] for a in agents]))
        return {a: actions[i] for i, a in enumerate(agents)}


class SB3Policy(ArrayPolicy):
    """A stable-baselines3 model as a harness policy, with parameter sharing over the followers.

    Args:
        model: anything with SB3's ``predict(obs (n, D), state, episode_start, deterministic=...)``:
            a ``PPO`` or sb3-contrib ``RecurrentPPO``, or a loaded checkpoint's :class:`PolicyModel`.
        normalizer: a ``VecNormalize`` (its ``normalize_obs`` is applied) or None.
        deterministic: use the mean action (default) rather than a sample.
        reference, residual_scale: for a residual policy, the action is
            ``reference.act(obs) + residual_scale * model's action`` (as in training). A
            reference on ``features`` observations runs the perception pipeline, whose
            trackers keep state: called on a dict, its rows stay fixed per follower for the
            episode, and :meth:`reset` (called by the harness) clears them.
        memory: the observations' memory the model was trained behind (:mod:`.memory`;
            frame stacking or the Kalman filter), or None.
        agents: the followers' names in a fixed order (``env.possible_agents``): with memory or
            a recurrent model, follower ``agents[i]`` keeps row i of the memory and of the LSTM
            state for the whole episode, also after other followers have finished.

    A recurrent model's LSTM state is kept per row and started afresh (``episode_start``)
    at the first call after :meth:`reset`, as in training, where each slot starts again
    with its world. :meth:`act` maps observations ``(n, D)`` to actions ``(n, 2)``; with
    memory or an LSTM its rows must be the same followers from call to call (``rows``: the
    rows that step, the others keep their state). Calling the policy on a dict of
    observations returns the dict of actions. ``image`` observations (a ``Dict`` per follower)
    are stacked key by key; they run without memory, residual or LSTM.
    """

    def __init__(self, model, normalizer=None, deterministic: bool = True, reference=None,
                 residual_scale: float | None = None, memory=None, agents=None):
        if (reference is None) != (residual_scale is None):
            raise ValueError("a residual policy needs both reference and residual_scale")
        self.model = model
        self.normalizer = normalizer
        self.deterministic = deterministic
        self.reference = reference
        self.residual_scale = residual_scale
        self.memory = memory
        self.agents = list(agents) if agents is not None else None
        policy = getattr(model, "policy", None)
        self.recurrent = getattr(policy, "lstm_actor", None) is not None
        self.reset()

    @property
    def stateful(self) -> bool:
        """Whether the policy carries state from step to step (memory or an LSTM)."""
        return self.memory is not None or self.recurrent

    def act(self, obs, rows=None) -> np.ndarray:
        if isinstance(obs, dict):                 # obs_mode image: a dict of stacked arrays, no memory, no residual
            if self.memory is not None or self.reference is not None or self.recurrent:
                raise ValueError("SB3Policy on dict observations (obs_mode image) runs without memory, residual "
                                 "reference or LSTM")
            if self.normalizer is not None:
                obs = self.normalizer.normalize_obs(obs)
            with one_torch_thread():
                actions, _ = self.model.predict(obs, deterministic=self.deterministic)
            return np.asarray(actions, dtype=np.float32).reshape(len(next(iter(obs.values()))), -1)
        o = np.asarray(obs, dtype=np.float32)
        flat = o.reshape(-1, o.shape[-1])
        if self.memory is not None:
            flat = self.memory.step(flat, rows)
        remembered = flat
        if self.normalizer is not None:
            flat = self.normalizer.normalize_obs(flat)
        with one_torch_thread():
            if self.recurrent:
                actions = self._recurrent_actions(flat, rows)
            else:
                actions, _ = self.model.predict(flat, deterministic=self.deterministic)
        actions = np.asarray(actions, dtype=np.float32).reshape(o.shape[:-1] + (-1,))
        if self.reference is not None:   # eq. (13) reads the filter memory's output where it is the filter
            base = remembered.reshape(o.shape[:-1] + (-1,)) if getattr(self.memory, "reference_reads", False) else o
            actions = residual_action(self.reference, base, actions, self.residual_scale).astype(np.float32)
        return actions

    def _recurrent_actions(self, flat: np.ndarray, rows) -> np.ndarray:
        """The LSTM's actions for the rows that step; each row keeps its own state."""
        n = len(flat)
        if self._lstm is None or self._lstm[0].shape[1] != n:
            if self._lstm is not None:
                raise ValueError(f"this recurrent policy holds {self._lstm[0].shape[1]} rows since its last reset, "
                                 f"got observations of {n}; call reset() at each episode's start")
            shape = self.model.policy.lstm_hidden_state_shape     # (layers, 1, hidden)
            zeros = np.zeros((shape[0], n, shape[2]), np.float32)
            self._lstm, self._starts = (zeros, zeros.copy()), np.ones(n, dtype=bool)
        sel = np.arange(n) if rows is None else np.flatnonzero(np.asarray(rows, dtype=bool))
        state = (self._lstm[0][:, sel], self._lstm[1][:, sel])
        actions, state = self.model.predict(flat[sel], state=state, episode_start=self._starts[sel],
                                            deterministic=self.deterministic)
        self._lstm[0][:, sel], self._lstm[1][:, sel] = state
        self._starts[sel] = False
        out = np.zeros((n,) + np.shape(actions)[1:], np.float32)
        out[sel] = actions
        return out

    def reset(self) -> None:
        """Start of an episode (the harness calls it): memory, LSTM state and a features reference start again."""
        if self.reference is not None and hasattr(self.reference, "reset"):
            self.reference.reset()
        if self.memory is not None:
            self.memory.reset()
        self._lstm, self._starts = None, None

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not observations:
            return {}
        if self.stateful:
            # every follower keeps its row for the episode; finished followers' rows are carried, not stepped
            full, present, index = fixed_rows(self.agents or sorted(observations), observations, "this policy")
            actions = self.act(full, None if present.all() else present)
            return {a: actions[index[a]] for a in observations}
        features = getattr(self.reference, "features", None)
        if features is None:
            return super().__call__(observations)
        # a features reference keeps one tracker row per follower for the whole episode, as the
        # reference policy alone does (FeedbackLinearizationPolicy.__call__), even as followers finish
        agents = list(observations)
        full, rows = features.rows(agents, np.stack([observations[a] for a in agents]))
        actions = self.act(full)
        return {a: actions[r] for a, r in zip(agents, rows)}


def _env_space(env):
    """The per-follower observation space of a ``FormationEnv`` or a ``FormationBatch``."""
    return env.batch.obs_model.space() if hasattr(env, "batch") else env.obs_model.space()


def sb3_policy(model, normalizer, cfg: dict, env=None, deterministic: bool = True) -> SB3Policy:
    """The harness policy of a model trained with config ``cfg``: its residual reference and its memory.

    ``env``: the environment it runs in (a ``FormationEnv``; default: the config's training
    task), which sets the reference's gains, the filter's step and the followers' rows.
    """
    env = env if env is not None else checkpoint_env(cfg)
    reference = FeedbackLinearizationPolicy(env) if cfg.get("residual_scale") is not None else None
    space = _env_space(env)
    memory = make_memory(cfg.get("memory"), env, space, env.obs_mode)
    return SB3Policy(model, normalizer, deterministic=deterministic, reference=reference,
                     residual_scale=cfg.get("residual_scale"), memory=memory,
                     agents=getattr(env, "possible_agents", None))


FORMAT = "omniform_env.checkpoint"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
POLICY_FILE = "policy.pt"
NORMALIZER_FILE = "normalizer.npz"
CONFIG_FILE = "config.yaml"
PICKLE_FILES = ("model.zip", "vecnormalize.pkl")
"""The files of stable-baselines3's own (pickle-based) checkpoint folder, loaded only with ``trust_pickle``."""
_MANIFEST_BYTES = 1 << 20

PICKLE_WARNING = ("{folder} is a stable-baselines3 pickle checkpoint: loading its model.zip and vecnormalize.pkl "
                  "unpickles them, which runs any code they hold. Load it only if you made it or trust who did, "
                  "and convert it once (omniform_env.rl.checkpoints.convert_checkpoint) to load it safely after")


class PickleCheckpointWarning(UserWarning):
    """A pickle-based checkpoint is being loaded (``trust_pickle=True``): its files could run code."""


@dataclass
class PolicyModel:
    """A policy network loaded from a checkpoint: what evaluation uses of SB3's ``PPO``.

    ``policy``: the ``ActorCriticPolicy``; ``predict`` is ``PPO.predict`` (which delegates to
    it), so actions are the same as from the ``PPO`` that was saved.
    """

    policy: Any
    observation_space: Any
    action_space: Any
    num_timesteps: int = 0

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        return self.policy.predict(observation, state, episode_start, deterministic)


def policy_kwargs(cfg: dict, spec: TaskSpec | None = None) -> dict:
    """The ``ActorCriticPolicy`` keywords of a training config (its ``policy`` block and the observation extractor)."""
    import torch

    pol = dict(cfg.get("policy", {}))
    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}[pol.pop("activation", "tanh")]
    kwargs = dict(pol, activation_fn=act)
    if "net_arch" in kwargs:
        kwargs["net_arch"] = list(kwargs["net_arch"])
    # a permutation-invariant extractor for features observations (its layout from the sensor block)
    spec = spec or TaskSpec.from_config(cfg)
    extractor = extractor_policy_kwargs(kwargs, SensorConfig.from_dict(spec.scenario.sensor), spec.obs_mode,
                                        spec.scenario.z_ground)
    kwargs.pop("features_extractor", None)
    kwargs.pop("features_extractor_kwargs", None)
    kwargs.update(extractor)
    return kwargs


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _space_record(space) -> dict:
    """An observation or action space as plain data: ``{"shape": [...], "dtype": "float32"}``, or a dict of them."""
    if isinstance(space, spaces.Dict):
        return {"dict": {key: _space_record(value) for key, value in space.spaces.items()}}
    return {"shape": [int(n) for n in space.shape], "dtype": str(space.dtype)}


def _trained_for(cfg: dict, spec: TaskSpec) -> dict:
    """What a checkpoint's policy expects, as the manifest records it and the loader checks it against config.yaml."""
    out = {"scenario": cfg.get("scenario"), "obs_mode": spec.obs_mode, "residual_scale": cfg.get("residual_scale"),
           "normalize_obs": bool((cfg.get("normalize") or {}).get("obs"))}
    # recorded only where they differ from a plain PPO without memory (older manifests have neither)
    if cfg.get("algorithm", "ppo") != "ppo":
        out["algorithm"] = cfg["algorithm"]
    memory = check_memory_config(cfg.get("memory"))
    if memory["kind"] != "none":
        out["memory"] = memory
    return out


def _normalizer_arrays(norm) -> dict[str, np.ndarray]:
    """A ``VecNormalize``'s statistics and settings as plain arrays (``normalizer.npz``, no pickle)."""
    arrays = {"norm_obs": np.bool_(norm.norm_obs), "norm_reward": np.bool_(norm.norm_reward),
              "clip_obs": np.float64(norm.clip_obs), "clip_reward": np.float64(norm.clip_reward),
              "gamma": np.float64(norm.gamma), "epsilon": np.float64(norm.epsilon),
              "ret_mean": np.asarray(norm.ret_rms.mean, np.float64),
              "ret_var": np.asarray(norm.ret_rms.var, np.float64),
              "ret_count": np.float64(norm.ret_rms.count)}
    if norm.norm_obs:
        rms = norm.obs_rms
        items = sorted(rms.items()) if isinstance(rms, dict) else [("", rms)]
        if isinstance(rms, dict):
            arrays["obs_keys"] = np.array([key for key, _ in items], dtype=str)
        for key, r in items:
            prefix = f"obs.{key}." if key else "obs_"
            arrays[prefix + "mean"] = np.asarray(r.mean, np.float64)
            arrays[prefix + "var"] = np.asarray(r.var, np.float64)
            arrays[prefix + "count"] = np.float64(r.count)
    return arrays


@contextlib.contextmanager
def _atomic_folder(folder: Path):
    """Write a folder atomically: yields a fresh sibling to fill, which then replaces ``folder`` by rename.

    A kill while writing leaves ``folder`` as it was (and a hidden ``.<name>.partial-*``
    sibling); the swap itself is two renames, so ``folder`` is at any moment either the
    old checkpoint whole, the new one whole, or absent, never a mix of the two.
    """
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tag = uuid.uuid4().hex[:8]
    tmp = folder.parent / f".{folder.name}.partial-{tag}"
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if folder.exists():
        old = folder.parent / f".{folder.name}.old-{tag}"
        os.rename(folder, old)
    os.rename(tmp, folder)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _package_version() -> str:
    """The installed omniform_env's version (its metadata: this layer does not import the package's front door)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("omniform_env")
    except PackageNotFoundError:
        return "unknown"


def _write_checkpoint(folder: Path, state: dict, normalizer, config_text: str, trained_for: dict,
                      extra_files: dict[str, bytes] | None = None) -> Path:
    """Write the safe checkpoint format into ``folder`` atomically (see :func:`save_checkpoint`)."""
    import torch

    with _atomic_folder(folder) as tmp:
        copies: dict = {}  # an extractor shared by actor and critic: one tensor under three names, saved once
        torch.save({k: copies.setdefault((v.data_ptr(), v.shape, v.stride()), v.detach().cpu().clone())
                    for k, v in state.items()}, tmp / POLICY_FILE)
        names = [POLICY_FILE, CONFIG_FILE]
        if normalizer is not None:
            with open(tmp / NORMALIZER_FILE, "wb") as fh:
                np.savez(fh, **_normalizer_arrays(normalizer))
            names.append(NORMALIZER_FILE)
        (tmp / CONFIG_FILE).write_text(config_text)
        for name, data in (extra_files or {}).items():
            (tmp / name).write_bytes(data)
        manifest = {"format": FORMAT, "format_version": FORMAT_VERSION, "package_version": _package_version(),
                    "files": {name: _sha256(tmp / name) for name in sorted(names)}, "trained_for": trained_for}
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return Path(folder)


def save_checkpoint(model, venv, cfg: dict, folder: Path, extra: dict | None = None) -> Path:
    """Write a checkpoint of ``model`` (SB3 ``PPO``) into ``folder``, atomically, in a format that loads without pickle.

    Files: ``policy.pt`` (the policy's ``state_dict``, loaded with
    ``torch.load(weights_only=True)``), ``normalizer.npz`` (the ``VecNormalize``
    statistics, when ``venv`` is one), ``config.yaml`` (the resolved training config
    plus a ``checkpoint`` block: ``extra`` and the step count) and ``manifest.json``
    (format, package version, the SHA-256 of each file, and what the policy was trained
    for: scenario, obs mode, residual scale, observation normalisation, observation and
    action spaces, steps). An existing ``folder`` is replaced whole, never partly.
    """
    from stable_baselines3.common.vec_env import VecNormalize

    spec = TaskSpec.from_config(cfg)
    saved = dict(copy.deepcopy(cfg), checkpoint=dict(extra or {}, timesteps=int(model.num_timesteps)))
    trained_for = dict(_trained_for(cfg, spec), observation_space=_space_record(model.observation_space),
                       action_space=_space_record(model.action_space), timesteps=int(model.num_timesteps))
    normalizer = venv if isinstance(venv, VecNormalize) else None
    return _write_checkpoint(Path(folder), model.policy.state_dict(), normalizer,
                             yaml.safe_dump(saved, sort_keys=False), trained_for)


def convert_checkpoint(source: str | Path, target: str | Path | None = None, *, trust_pickle: bool = False) -> Path:
    """Rewrite a stable-baselines3 pickle checkpoint folder (``model.zip``, ``vecnormalize.pkl``) in the safe format.

    ``target`` (default: ``source`` itself, in place) receives ``policy.pt``,
    ``normalizer.npz``, ``manifest.json``, the same ``config.yaml`` byte for byte and the
    folder's other files (``evaluations.json``, ...), but not the pickle files. Loading
    the source unpickles it, so ``trust_pickle=True`` must be given. The converted policy
    acts exactly as the source did (same weights, same statistics).
    """
    if not trust_pickle:
        raise ConfigError(f"converting {source} unpickles its model.zip and vecnormalize.pkl (which runs any code "
                          f"they hold): pass trust_pickle=True if you trust the folder")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PickleCheckpointWarning)
        ck = load_checkpoint(source, trust_pickle=True)
    if (ck.folder / MANIFEST).is_file():
        raise ConfigError(f"{ck.folder} is already in the safe format ({MANIFEST})")
    spec = TaskSpec.from_config(ck.config)
    trained_for = dict(_trained_for(ck.config, spec), observation_space=_space_record(ck.model.observation_space),
                       action_space=_space_record(ck.model.action_space), timesteps=int(ck.model.num_timesteps))
    own = set(PICKLE_FILES) | {POLICY_FILE, NORMALIZER_FILE, CONFIG_FILE, MANIFEST}
    extra = {p.name: p.read_bytes() for p in sorted(ck.folder.iterdir()) if p.is_file() and p.name not in own}
    return _write_checkpoint(Path(target) if target is not None else ck.folder, ck.model.policy.state_dict(),
                             ck.normalizer, (ck.folder / CONFIG_FILE).read_text(), trained_for, extra)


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
    if not (folder / "config.yaml").is_file() or _is_checkpoint(folder):
        return False
    try:
        cfg = read_yaml(folder / "config.yaml", ConfigError)
    except ConfigError:
        return False
    return isinstance(cfg, dict) and cfg.get("framework") == "rllib"


def load_rllib_checkpoint(folder: str | Path, trust_pickle: bool = False) -> Checkpoint:
    """Load the shared policy of a ``baselines/train_rllib.py`` run (extra ``rllib``, ray in its own environment).

    ``folder`` is the run's ``--out`` (its ``config.yaml`` names the checkpoint
    folder and the policy id) or the checkpoint folder inside it. RLlib restores a
    module from pickled state, so it loads only with ``trust_pickle=True``.
    """
    folder = Path(folder)
    run_dir = folder if (folder / "config.yaml").is_file() else folder.parent
    if not (run_dir / "config.yaml").is_file():
        raise ConfigError(f"no config.yaml beside the RLlib checkpoint {folder} (train_rllib.py writes it)")
    cfg = read_yaml(run_dir / "config.yaml", ConfigError)
    if not isinstance(cfg, dict) or "scenario" not in cfg:
        raise ConfigError(f"{run_dir / 'config.yaml'}: an RLlib run config needs a 'scenario' key")
    inside = (folder / Path(*RLLIB_MODULE_PATH)).is_dir()
    checkpoint = folder if inside else run_dir / cfg.get("checkpoint", "checkpoint")
    module_dir = checkpoint / Path(*RLLIB_MODULE_PATH) / str(cfg.get("policy_id", "shared"))
    if not module_dir.is_dir():
        raise FileNotFoundError(f"no RLModule of policy {cfg.get('policy_id', 'shared')!r} in {checkpoint} "
                                f"(expected {module_dir})")
    require("ray.rllib", "rllib")
    if not trust_pickle:
        raise ConfigError(f"{module_dir} is an RLlib checkpoint: RLlib unpickles its state, which runs any code it "
                          f"holds, so it is refused; if you trust it, pass --trust-pickle (trust_pickle=True)")
    warnings.warn(PICKLE_WARNING.format(folder=module_dir).replace("a stable-baselines3", "an RLlib").replace(
        "its model.zip and vecnormalize.pkl", "its module state"), PickleCheckpointWarning, stacklevel=2)
    from ray.rllib.core.rl_module.rl_module import RLModule

    try:
        module = RLModule.from_checkpoint(str(module_dir))
    except Exception as exc:  # ray raises its own kinds on a bad or incompatible checkpoint
        raise ConfigError(f"{module_dir} is not a loadable RLlib RLModule: {type(exc).__name__}: {exc}") from None
    return Checkpoint(module, None, cfg, checkpoint, kind="rllib")


def _is_checkpoint(folder: Path) -> bool:
    return (folder / MANIFEST).is_file() or (folder / "model.zip").is_file()


def load_any_checkpoint(folder: str | Path, device: str = "cpu", trust_pickle: bool = False) -> Checkpoint:
    """A PPO checkpoint (:func:`load_checkpoint`) or an RLlib one (:func:`load_rllib_checkpoint`), by its files."""
    if is_rllib_checkpoint(folder):
        return load_rllib_checkpoint(folder, trust_pickle=trust_pickle)
    return load_checkpoint(folder, device, trust_pickle=trust_pickle)


def load_checkpoint(folder: str | Path, device: str = "cpu", trust_pickle: bool = False) -> Checkpoint:
    """Load a checkpoint folder written by :func:`save_checkpoint` (or by :func:`train`: its ``final/``).

    ``folder`` may be a training run's output folder; its ``final`` checkpoint is used.
    The safe format (``manifest.json``) loads without unpickling anything, and only if
    every file matches its hash in the manifest and ``config.yaml`` matches what the
    manifest says the policy was trained for (scenario, obs mode, residual scale,
    observation normalisation, observation space). A stable-baselines3 pickle folder
    (``model.zip``, ``vecnormalize.pkl``, no manifest) loads only with
    ``trust_pickle=True``, with a :class:`PickleCheckpointWarning`: unpickling runs any
    code the files hold. Every refusal is a :class:`~omniform_env.rl.config.ConfigError`
    naming the file and the mismatch (a missing folder: ``FileNotFoundError``).
    """
    require("stable_baselines3", "train")
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"checkpoint folder not found: {folder}")
    if not _is_checkpoint(folder) and _is_checkpoint(folder / "final"):
        folder = folder / "final"
    if (folder / MANIFEST).is_file():
        return _load_safe(folder, device)
    if (folder / "model.zip").is_file():
        if not trust_pickle:
            raise ConfigError(f"{folder} is a stable-baselines3 pickle checkpoint (model.zip, no {MANIFEST}): loading "
                              f"it would run any code its files hold, so it is refused; if you trust it, pass "
                              f"--trust-pickle (trust_pickle=True), or convert it once with convert_checkpoint")
        warnings.warn(PICKLE_WARNING.format(folder=folder), PickleCheckpointWarning, stacklevel=2)
        return _load_pickled(folder, device)
    raise FileNotFoundError(f"no {MANIFEST} in {folder} (a checkpoint folder holds {MANIFEST}, {POLICY_FILE} and "
                            f"{CONFIG_FILE}, as written by train)")


def _read_manifest(folder: Path) -> dict:
    path = folder / MANIFEST
    if path.stat().st_size > _MANIFEST_BYTES:
        raise ConfigError(f"{path} is larger than {_MANIFEST_BYTES} bytes: not a checkpoint manifest")
    try:
        manifest = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ConfigError(f"{path} is not an omniform_env checkpoint manifest (format must be {FORMAT!r})")
    version = manifest.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or not 1 <= version <= FORMAT_VERSION:
        raise ConfigError(f"{path}: format_version {version!r} is not one this package reads (1..{FORMAT_VERSION})")
    files, trained = manifest.get("files"), manifest.get("trained_for")
    allowed = {POLICY_FILE, NORMALIZER_FILE, CONFIG_FILE}
    if not isinstance(files, dict) or not {POLICY_FILE, CONFIG_FILE} <= set(files) or not set(files) <= allowed \
            or not all(isinstance(v, str) and len(v) == 64 for v in files.values()):
        raise ConfigError(f"{path}: 'files' must map {POLICY_FILE}, {CONFIG_FILE} (and {NORMALIZER_FILE}) to "
                          f"SHA-256 hex digests, got {shown(files)}")
    if not isinstance(trained, dict):
        raise ConfigError(f"{path}: 'trained_for' must be a mapping, got {shown(trained)}")
    return manifest


def _refuse(folder: Path, what: str) -> ConfigError:
    return ConfigError(f"checkpoint {folder} refused: {what}; nothing was loaded")


def _load_safe(folder: Path, device: str) -> Checkpoint:
    """The safe format: hashes and the manifest's record checked first, then plain data and weights only."""
    import torch

    manifest = _read_manifest(folder)
    files, trained = manifest["files"], manifest["trained_for"]
    if (folder / NORMALIZER_FILE).exists() and NORMALIZER_FILE not in files:
        raise _refuse(folder, f"{NORMALIZER_FILE} is not listed in {MANIFEST}")
    for name in files:
        if not (folder / name).is_file():
            raise _refuse(folder, f"{name}, listed in {MANIFEST}, is missing")
    cfg = read_yaml(folder / CONFIG_FILE, ConfigError)
    try:
        check_train_config(cfg, checkpoint=True)
    except ConfigError as exc:
        raise ConfigError(f"{folder / CONFIG_FILE}: {exc}") from None
    spec = TaskSpec.from_config(cfg)
    # the record first, so an edited config.yaml is refused by what changed, then the hash of every file
    expected = _trained_for(cfg, spec)
    for key, value in expected.items():
        if key not in trained:
            raise _refuse(folder, f"{MANIFEST} does not say what {key} it was trained for")
        if trained[key] != value:
            raise _refuse(folder, f"{MANIFEST} says the policy was trained for {key} {trained[key]!r}, but "
                                  f"{CONFIG_FILE} says {value!r}")
    for name, digest in sorted(files.items()):
        if _sha256(folder / name) != digest:
            raise _refuse(folder, f"{name} does not match its SHA-256 in {MANIFEST} (edited or swapped since the save)")
    normalized_obs = bool((cfg.get("normalize") or {}).get("obs"))
    if normalized_obs and NORMALIZER_FILE not in files:
        raise _refuse(folder, f"{CONFIG_FILE} says normalize.obs: true, but there is no {NORMALIZER_FILE}: the policy "
                              f"expects normalised observations")
    for key in ("algorithm", "memory"):                        # recorded only when set: none may be added
        if key in trained and key not in expected:
            raise _refuse(folder, f"{MANIFEST} says the policy was trained with {key} {trained[key]!r}, but "
                                  f"{CONFIG_FILE} says none")
    venv = make_sb3_vec_env(spec, 1, memory=cfg.get("memory"))
    for key, space in (("observation_space", venv.observation_space), ("action_space", venv.action_space)):
        if trained.get(key) != _space_record(space):
            raise _refuse(folder, f"{MANIFEST} says the policy was trained on the {key} {shown(trained.get(key))}, "
                                  f"but {CONFIG_FILE}'s task gives {_space_record(space)}")
    use_sde = bool((cfg.get("ppo") or {}).get("use_sde", False))
    policy_class = algorithm_classes(cfg.get("algorithm", "ppo"))[1]
    kwargs = policy_kwargs(cfg, spec)
    if isinstance(venv.observation_space, spaces.Dict):   # obs_mode image: the extractor of training's MultiInputPolicy
        from stable_baselines3.common.torch_layers import CombinedExtractor

        kwargs.setdefault("features_extractor_class", CombinedExtractor)
    policy = policy_class(venv.observation_space, venv.action_space, lambda _: 0.0, use_sde=use_sde, **kwargs)
    try:
        state = torch.load(folder / POLICY_FILE, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch refuses anything but tensors and plain containers, each in its own kind
        raise _refuse(folder, f"{POLICY_FILE} is not a weights-only torch state dict ({type(exc).__name__}: "
                              f"{' '.join(str(exc).split())[:200]})") from None
    own = policy.state_dict()
    if not isinstance(state, dict) or set(state) != set(own) \
            or any(not isinstance(state[k], torch.Tensor) or state[k].shape != own[k].shape for k in own):
        bad = sorted(set(own) ^ set(state)) if isinstance(state, dict) else [type(state).__name__]
        bad = bad or [k for k in own if not isinstance(state[k], torch.Tensor) or state[k].shape != own[k].shape]
        raise _refuse(folder, f"{POLICY_FILE} does not fit the policy of {CONFIG_FILE} (first difference: {bad[0]})")
    policy.load_state_dict(state)
    policy.to(device)
    normalizer = _load_normalizer(folder, venv, normalized_obs) if NORMALIZER_FILE in files else None
    model = PolicyModel(policy, venv.observation_space, venv.action_space, int(trained.get("timesteps", 0)))
    ck = Checkpoint(model, normalizer, cfg, folder)
    check_observation_size(ck, spec.batch(1).obs_model.space(), "its own config")
    return ck


def _load_normalizer(folder: Path, venv, normalized_obs: bool):
    """``normalizer.npz`` as a ``VecNormalize`` over ``venv`` (evaluation mode), read with ``allow_pickle=False``."""
    from stable_baselines3.common.vec_env import VecNormalize

    path = folder / NORMALIZER_FILE
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except Exception as exc:  # zipfile and numpy raise their own kinds on a bad file
        raise _refuse(folder, f"{NORMALIZER_FILE} is not a plain npz file ({type(exc).__name__}: {exc})") from None
    scalars = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon", "ret_mean", "ret_var",
               "ret_count")
    missing = [key for key in scalars if key not in arrays or arrays[key].shape != ()]
    if missing:
        raise _refuse(folder, f"{NORMALIZER_FILE} has no scalar {missing[0]!r}")
    if bool(arrays["norm_obs"]) != normalized_obs:
        raise _refuse(folder, f"{NORMALIZER_FILE} has norm_obs {bool(arrays['norm_obs'])}, but {CONFIG_FILE} says "
                              f"normalize.obs: {normalized_obs}")
    norm = VecNormalize(venv, training=False, norm_obs=normalized_obs, norm_reward=False,
                        clip_obs=float(arrays["clip_obs"]), clip_reward=float(arrays["clip_reward"]),
                        gamma=float(arrays["gamma"]), epsilon=float(arrays["epsilon"]))
    norm.ret_rms.mean, norm.ret_rms.var = arrays["ret_mean"], arrays["ret_var"]
    norm.ret_rms.count = float(arrays["ret_count"])
    if normalized_obs:
        rms = norm.obs_rms
        for key, r in (sorted(rms.items()) if isinstance(rms, dict) else [("", rms)]):
            prefix = f"obs.{key}." if key else "obs_"
            for part in ("mean", "var", "count"):
                value = arrays.get(prefix + part)
                want = () if part == "count" else r.mean.shape
                if value is None or value.shape != want or not np.isfinite(value).all():
                    raise _refuse(folder, f"{NORMALIZER_FILE}: {prefix + part} must be finite of shape {want}, got "
                                          f"{None if value is None else value.shape}")
            r.mean, r.var, r.count = arrays[prefix + "mean"], arrays[prefix + "var"], float(arrays[prefix + "count"])
    return norm


def _load_pickled(folder: Path, device: str) -> Checkpoint:
    """A stable-baselines3 pickle folder (``model.zip``, ``vecnormalize.pkl``): only after ``trust_pickle``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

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
    space = memory_space(ck.config.get("memory"), space)     # what the policy sees behind its memory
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
        raise ConfigError(f"the normaliser of {ck.folder} normalises observations of shape "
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


def checkpoint_policy(folder: str | Path | Checkpoint, deterministic: bool = True, env=None,
                      trust_pickle: bool = False):
    """A harness policy (dict of observations -> dict of actions) from a PPO or RLlib checkpoint.

    ``folder``: a loaded :class:`Checkpoint`, a checkpoint folder or a shipped policy's name
    (:func:`resolve_checkpoint`); ``trust_pickle`` as for :func:`load_checkpoint`.
    A residual checkpoint (config ``residual_scale``) adds its learned action to
    eq. (13)'s, taken with the gains and actuator scale of ``env`` (the environment
    it will run in; default: the checkpoint's training scenario). A checkpoint trained
    behind memory (config ``memory``) runs behind the same memory, one row per follower of
    ``env.possible_agents`` (:func:`sb3_policy`). With ``env`` the observation size is
    checked first (:func:`check_observation_size`).
    """
    ck = folder if isinstance(folder, Checkpoint) else load_any_checkpoint(resolve_checkpoint(folder),
                                                                            trust_pickle=trust_pickle)
    if env is not None:  # a FormationEnv, or a FormationBatch
        space = _env_space(env)
        check_observation_size(ck, space, f"the environment ({env.scenario.name}, obs_mode {env.obs_mode!r})")
    if ck.kind == "rllib":
        return RLlibPolicy(ck.model, deterministic=deterministic)
    return sb3_policy(ck.model, ck.normalizer, ck.config, env, deterministic)


def checkpoint_env(cfg: dict) -> FormationEnv:
    """The evaluation environment of a training config (:meth:`TaskSpec.from_config`)."""
    return FormationEnv(TaskSpec.from_config(cfg))


def shipped_policies() -> dict[str, Path]:
    """The shipped policies by name (``ppo_random_leader``, ...): the folders of :data:`PRETRAINED_DIR`."""
    if not PRETRAINED_DIR.is_dir():
        return {}
    return {p.name: p for p in sorted(PRETRAINED_DIR.iterdir()) if (p / MANIFEST).is_file()}


def resolve_checkpoint(name: str | Path) -> Path:
    """A checkpoint folder from a path, or else from a shipped policy's name; ``FileNotFoundError`` names both."""
    path = Path(name)
    if path.exists():
        return path
    shipped = shipped_policies()
    if str(name) in shipped:
        return shipped[str(name)]
    raise FileNotFoundError(f"checkpoint {str(name)!r} is neither a folder nor a shipped policy "
                            f"(shipped: {', '.join(shipped) or 'none found'})")


def make_policy(name: str, env: FormationEnv, trust_pickle: bool = False) -> Callable:
    """A policy for ``env`` by name: ``reference``, ``zero``, ``random``, a shipped policy, or a checkpoint folder.

    Checkpoints are PPO (safe format; pickle folders with ``trust_pickle``) or RLlib
    (``trust_pickle``). A folder of the name wins over a shipped policy of the name.
    """
    if name in POLICIES:
        return make_named_policy(name, env)
    if Path(name).is_dir() or str(name) in shipped_policies():
        return checkpoint_policy(resolve_checkpoint(name), env=env, trust_pickle=trust_pickle)
    raise ValueError(f"unknown policy {name!r} (available: {', '.join(POLICIES)}, a shipped policy: "
                     f"{', '.join(shipped_policies()) or 'none found'}, or a checkpoint folder)")
