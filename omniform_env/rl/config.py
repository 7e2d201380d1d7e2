"""The PPO training config: ``configs/ppo.yaml`` merged and checked key by key.

Every key is checked on load and a bad one raises :class:`ConfigError` naming it
(``ppo.clip_range_vf``, ``eval.seeds``). The ``ppo`` block takes every keyword of
stable-baselines3's ``PPO`` and the ``policy`` block every keyword of its
``MlpPolicy`` (``ActorCriticPolicy``), checked against their signatures, so a new
SB3 argument needs no change here; values are checked against the annotations
(``n_steps: int``, ``clip_range_vf: float | None``, ...). Keywords the config sets
elsewhere (``seed``, ``device``, ``policy_kwargs``, ``tensorboard_log``, ...) are
refused in the blocks, naming the key that sets them.
"""

from __future__ import annotations

import collections.abc
import inspect
import math
import re
import types
import typing
from pathlib import Path
from typing import Any

from ..checks import shown
from ..env.batch import TaskSpec
from ..sim.scenario import CONFIG_DIR, merge_overrides, read_yaml, scenario_files
from .memory import check_memory_config

_SUMMARY_MODES = ("oracle", "segmented", "image_segmented")   # the observation modes in the summary layout

__all__ = ["ConfigError", "PPO_CONFIG", "load_train_config", "check_train_config", "ppo_keywords",
           "policy_keywords", "train_recipes", "ALGORITHMS", "algorithm_classes",
           "check_extractor_config", "EXTRACTORS", "POOLINGS", "DEEP_SETS_DEFAULTS", "CLONING_DEFAULTS"]

PPO_CONFIG = CONFIG_DIR / "ppo.yaml"


class ConfigError(ValueError):
    """A training config or a checkpoint is invalid; the message names the key or the file."""


_KEYS = {
    "scenario", "scenario_overrides", "obs_mode", "num_worlds", "total_timesteps", "max_minutes", "seed",
    "device", "torch_threads", "lr_final", "normalize", "policy", "ppo", "eval", "checkpoint_freq", "tensorboard",
    "residual_scale", "recipe", "init_from", "cloning", "algorithm", "memory",
}
ALGORITHMS = ("ppo", "recurrent_ppo")
"""``algorithm``: stable-baselines3's ``PPO`` (``MlpPolicy``), or sb3-contrib's ``RecurrentPPO``
(``MlpLstmPolicy``, extra ``recurrent``), whose LSTM state is kept per follower."""
_NORMALIZE_KEYS = {"obs", "reward", "clip_obs"}
_EVAL_KEYS = {"freq", "seeds", "seed_start", "transient"}
ACTIVATIONS = ("tanh", "relu", "elu")

# PPO / ActorCriticPolicy keywords the config sets from its own keys: the block may not set them too
_PPO_SET_ELSEWHERE = {"policy": "algorithm (MlpPolicy; MlpLstmPolicy for recurrent_ppo)",
                      "env": "the SB3VecEnv of the scenario", "seed": "seed",
                      "device": "device", "policy_kwargs": "the policy block", "tensorboard_log": "tensorboard",
                      "_init_setup_model": "stable-baselines3"}
_POLICY_SET_ELSEWHERE = {"observation_space": "the environment", "action_space": "the environment",
                         "lr_schedule": "ppo.learning_rate and lr_final", "activation_fn": "policy.activation",
                         "use_sde": "ppo.use_sde", "features_extractor_class": "policy.features_extractor"}
# value ranges SB3 would otherwise refuse with a bare assert, or not at all
_RANGES = {"ppo.learning_rate": (0.0, None, True), "ppo.n_steps": (1, None, False),
           "ppo.batch_size": (2, None, False), "ppo.n_epochs": (1, None, False), "ppo.gamma": (0.0, 1.0, False),
           "ppo.gae_lambda": (0.0, 1.0, False), "ppo.clip_range": (0.0, None, True),
           "ppo.clip_range_vf": (0.0, None, True), "ppo.ent_coef": (0.0, None, False),
           "ppo.vf_coef": (0.0, None, False), "ppo.max_grad_norm": (0.0, None, True),
           "ppo.target_kl": (0.0, None, True), "ppo.stats_window_size": (1, None, False)}


# the permutation-invariant features extractors of omniform_env.rl.extractors (policy.features_extractor)
EXTRACTORS = ("deep_sets",)
POOLINGS = ("mean", "max")
EXTRACTOR_ACTIVATIONS = ("relu", "tanh", "elu")

DEEP_SETS_DEFAULTS: dict[str, Any] = {
    "point_net": [32],         # widths of the shared per-point MLP
    "pooling": ["mean", "max"],  # masked pooling over the valid points, concatenated
    "activation": "relu",
    "header_context": True,    # the header (desired pixel, last command, ...) is an input of every point's MLP
    "pixel_scale": 1.0,        # pixels are within the unit circle (image units)
    "flow_scale": 30.0,        # flows: std ~0.03 image units/s on random_leader, so ~1 after scaling
    "command_scale": 1.0,      # last command [m/s, rad/s], within the actuator limits 1.5
    "ego_flow": False,         # also give each point its newest flow minus eq. (14)'s ground flow H(p) u_last
}
# behaviour cloning of the reference before PPO (omniform_env.rl.cloning): the optional cloning block
CLONING_DEFAULTS: dict[str, Any] = {
    "timesteps": 0,            # follower-steps of reference-labelled rollouts; 0: no cloning
    "epochs": 4,               # passes over each round's samples (a round: num_worlds * F * ppo.n_steps)
    "batch_size": 512,
    "learning_rate": 1.0e-3,   # Adam, on the actor's mean action (mean squared error to the reference's)
    "dagger_from": 1.0,        # share of the rounds after which the learner acts (DAgger); 1.0: the reference always
}
# extractor kwargs taken from the scenario's sensor block (the observation's layout), not from the config
_FROM_SENSOR = ("num_points", "point_size", "z_ground")


def _positive_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 and v == v and v != float("inf")


def check_extractor_config(policy: dict) -> dict:
    """Check the extractor keys of a ``policy`` block; returns the resolved kwargs (defaults filled) or {}.

    Raises :class:`~omniform_env.rl.config.ConfigError` naming ``policy.features_extractor`` or
    ``policy.features_extractor_kwargs.<key>``.
    """
    name = policy.get("features_extractor")
    kwargs = policy.get("features_extractor_kwargs")
    if name is None:
        if kwargs:
            raise ConfigError("policy.features_extractor_kwargs needs policy.features_extractor "
                                       f"(one of {', '.join(EXTRACTORS)})")
        return {}
    if name not in EXTRACTORS:
        raise ConfigError(f"policy.features_extractor must be one of {', '.join(EXTRACTORS)} or null, "
                                   f"got {shown(name)}")
    if kwargs is None:
        kwargs = {}
    if not isinstance(kwargs, dict):
        raise ConfigError(f"policy.features_extractor_kwargs must be a mapping, got {shown(kwargs)}")
    where = "policy.features_extractor_kwargs"
    for key in kwargs:
        if key in _FROM_SENSOR:
            raise ConfigError(f"{where}.{key} cannot be set: it comes from the scenario's sensor block")
        if key not in DEEP_SETS_DEFAULTS:
            raise ConfigError(f"unknown key {where}.{key} (allowed: {', '.join(DEEP_SETS_DEFAULTS)})")
    out = dict(DEEP_SETS_DEFAULTS, **kwargs)
    net = out["point_net"]
    if (not isinstance(net, list) or not net
            or any(isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in net)):
        raise ConfigError(f"{where}.point_net must be a non-empty list of positive integers, got {shown(net)}")
    pool = out["pooling"]
    if (not isinstance(pool, list) or not pool or any(p not in POOLINGS for p in pool)
            or len(set(pool)) != len(pool)):
        raise ConfigError(f"{where}.pooling must be a non-empty list of distinct {' / '.join(POOLINGS)}, "
                                   f"got {shown(pool)}")
    if out["activation"] not in EXTRACTOR_ACTIVATIONS:
        raise ConfigError(f"{where}.activation must be one of {', '.join(EXTRACTOR_ACTIVATIONS)}, "
                                   f"got {shown(out['activation'])}")
    for key in ("header_context", "ego_flow"):
        if not isinstance(out[key], bool):
            raise ConfigError(f"{where}.{key} must be true or false, got {shown(out[key])}")
    for key in ("pixel_scale", "flow_scale", "command_scale"):
        if not _positive_number(out[key]):
            raise ConfigError(f"{where}.{key} must be a positive number, got {shown(out[key])}")
    out["point_net"], out["pooling"] = list(net), list(pool)
    return out


def algorithm_classes(algorithm: str = "ppo") -> tuple[type, type]:
    """``(algorithm class, policy class)`` of ``algorithm`` (:data:`ALGORITHMS`); a missing package names its extra."""
    from ..extras import require

    if algorithm == "recurrent_ppo":
        require("sb3_contrib", "recurrent")
        from sb3_contrib import RecurrentPPO
        from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

        return RecurrentPPO, RecurrentActorCriticPolicy
    require("stable_baselines3", "train")
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import ActorCriticPolicy

    return PPO, ActorCriticPolicy


def ppo_keywords(algorithm: str = "ppo") -> dict[str, inspect.Parameter]:
    """The keyword parameters of stable-baselines3's ``PPO`` (or sb3-contrib's ``RecurrentPPO``)."""
    cls = algorithm_classes(algorithm)[0]
    return {n: p for n, p in inspect.signature(cls.__init__).parameters.items() if n != "self"}


def policy_keywords(algorithm: str = "ppo") -> dict[str, inspect.Parameter]:
    """The keyword parameters of ``MlpPolicy`` (``ActorCriticPolicy``; ``MlpLstmPolicy`` for ``recurrent_ppo``)."""
    cls = algorithm_classes(algorithm)[1]
    return {n: p for n, p in inspect.signature(cls.__init__).parameters.items() if n != "self"}


def _is_real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _matches(value, annotation) -> bool:
    """Whether a YAML ``value`` fits ``annotation`` (callables, classes and devices cannot come from YAML)."""
    if annotation is Any:
        return True
    if annotation is None or annotation is type(None):
        return value is None
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, a) for a in args)
    if annotation is bool:
        return isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation is float:
        return _is_real(value)
    if annotation is str:
        return isinstance(value, str)
    if origin is list or annotation is list:
        return isinstance(value, list) and (not args or all(_matches(v, args[0]) for v in value))
    if origin is dict or annotation is dict:
        return isinstance(value, dict) and (not args or all(_matches(k, args[0]) and _matches(v, args[1])
                                                            for k, v in value.items()))
    return False


def _describe(annotation) -> str:
    """What a YAML value of ``annotation`` may be, in words (only the kinds a YAML file can give)."""
    if annotation is None or annotation is type(None):
        return "null"
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        words = [w for w in (_describe(a) for a in args) if w]
        return " or ".join(dict.fromkeys(words))
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string", Any: "any value"}
    if annotation in names:
        return names[annotation]
    if origin is list:
        plural = {bool: "true/false values", int: "integers", float: "numbers", str: "strings"}
        return f"a list of {plural.get(args[0], 'values') if args else 'values'}"
    if origin is dict or annotation is dict:
        return "a mapping"
    return ""  # a callable, a class, a device: not from a config file


def _own_block(cfg: dict, block: str, allowed: set[str]) -> dict:
    """The ``block`` mapping of a config whose keys are this project's own (not an SB3 signature's)."""
    value = cfg.get(block, {}) or {}
    if not isinstance(value, dict):
        raise ConfigError(f"{block} must be a mapping, got {shown(value)}")
    if set(value) - allowed:
        raise ConfigError(f"unknown key {block}.{sorted(set(value) - allowed)[0]} in the PPO config "
                          f"(allowed: {', '.join(sorted(allowed))})")
    return value


def _check_block(block: str, value, parameters: dict[str, inspect.Parameter], elsewhere: dict[str, str],
                 ours: set[str] = frozenset()) -> None:
    """Check the ``block`` mapping of the config against a stable-baselines3 signature."""
    if not isinstance(value, dict):
        raise ConfigError(f"{block} must be a mapping, got {shown(value)}")
    for key, v in value.items():
        where = f"{block}.{key}"
        if key in ours:
            continue
        if key in elsewhere:
            raise ConfigError(f"{where} cannot be set in the {block} block: it is set by {elsewhere[key]}")
        if key not in parameters:
            allowed = sorted((set(parameters) - set(elsewhere)) | set(ours))
            raise ConfigError(f"unknown key {where} in the PPO config (allowed: {', '.join(allowed)})")
        annotation = parameters[key].annotation
        if annotation is inspect.Parameter.empty:
            continue
        if not _matches(v, annotation):
            words = _describe(annotation)
            if not words:
                raise ConfigError(f"{where} cannot be set from a config file (it takes a Python object)")
            parts = typing.get_args(annotation) if typing.get_origin(annotation) in (typing.Union, types.UnionType) \
                else (annotation,)
            only_null = words == "null" and any(not _describe(a) for a in parts)
            raise ConfigError(f"{where} must be {words}, got {shown(v)}"
                              + (" (its other values are Python objects, which a config file cannot give)"
                                 if only_null else ""))
        if where in _RANGES and v is not None:
            low, high, open_low = _RANGES[where]
            if (v <= low if open_low else v < low) or (high is not None and v > high):
                bound = f"{'>' if open_low else '>='} {low}" + (f" and <= {high}" if high is not None else "")
                raise ConfigError(f"{where} must be {bound}, got {shown(v)}")


def _integer(cfg: dict, key: str, low: int, *, optional: bool = False) -> None:
    value = cfg.get(key)
    if optional and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{key} must be an integer >= {low}{' or null' if optional else ''}, got {shown(value)}")


def _positive(cfg: dict, key: str, *, optional: bool = True) -> None:
    value = cfg.get(key)
    if optional and value is None:
        return
    if not _is_real(value) or value <= 0:
        raise ConfigError(f"{key} must be a positive number{' or null' if optional else ''}, got {shown(value)}")


def check_train_config(cfg: dict, *, checkpoint: bool = False) -> dict:
    """Check a resolved training config key by key; returns it. Raises :class:`ConfigError` naming the key.

    ``checkpoint``: the config of a saved checkpoint (it also holds a ``checkpoint`` record).
    """
    if not isinstance(cfg, dict):
        raise ConfigError(f"a training config must be a mapping of keys, got {shown(cfg)}")
    allowed = _KEYS | ({"checkpoint"} if checkpoint else set())
    unknown = sorted(set(map(str, cfg)) - allowed)
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]} in the PPO config (allowed: {', '.join(sorted(allowed))})")
    if "scenario" not in cfg:
        raise ConfigError("the PPO config has no 'scenario' key")
    if cfg.get("init_from") is not None and (not isinstance(cfg["init_from"], str) or not cfg["init_from"]):
        raise ConfigError(f"init_from must be a checkpoint folder (a path) or null, got {shown(cfg['init_from'])}")
    if not isinstance(cfg.get("recipe", ""), str):
        raise ConfigError(f"recipe must be the name of a block of configs/ppo.yaml, got {shown(cfg['recipe'])}")
    _integer(cfg, "num_worlds", 1)
    _integer(cfg, "total_timesteps", 1)
    _integer(cfg, "seed", 0)
    if "torch_threads" in cfg:
        _integer(cfg, "torch_threads", 1)
    _integer(cfg, "checkpoint_freq", 0, optional=True)
    for key in ("max_minutes", "lr_final", "residual_scale"):
        _positive(cfg, key)
    device = cfg.get("device", "cpu")
    if not isinstance(device, str) or not re.fullmatch(r"cpu|auto|mps|cuda(:\d+)?", device):
        raise ConfigError(f"device must be cpu, cuda, cuda:<index>, mps or auto, got {shown(device)}")
    if not isinstance(cfg.get("tensorboard", False), bool):
        raise ConfigError(f"tensorboard must be true or false, got {shown(cfg['tensorboard'])}")

    norm = _own_block(cfg, "normalize", _NORMALIZE_KEYS)
    for key in ("obs", "reward"):
        if not isinstance(norm.get(key, False), bool):
            raise ConfigError(f"normalize.{key} must be true or false, got {shown(norm[key])}")
    if "clip_obs" in norm and (not _is_real(norm["clip_obs"]) or norm["clip_obs"] <= 0):
        raise ConfigError(f"normalize.clip_obs must be a positive number, got {shown(norm['clip_obs'])}")

    ev = _own_block(cfg, "eval", _EVAL_KEYS)
    for key, low in (("freq", 0), ("seeds", 1), ("seed_start", 0)):
        if key in ev and (isinstance(ev[key], bool) or not isinstance(ev[key], int) or ev[key] < low):
            raise ConfigError(f"eval.{key} must be an integer >= {low}, got {shown(ev[key])}")
    if "transient" in ev and (not _is_real(ev["transient"]) or ev["transient"] < 0):
        raise ConfigError(f"eval.transient must be a number >= 0 [s], got {shown(ev['transient'])}")

    if cfg.get("cloning") is not None:
        cl = _own_block(cfg, "cloning", set(CLONING_DEFAULTS))
        for key, low in (("timesteps", 0), ("epochs", 1), ("batch_size", 1)):
            if key in cl and (isinstance(cl[key], bool) or not isinstance(cl[key], int) or cl[key] < low):
                raise ConfigError(f"cloning.{key} must be an integer >= {low}, got {shown(cl[key])}")
        if "learning_rate" in cl and (not _is_real(cl["learning_rate"]) or cl["learning_rate"] <= 0):
            raise ConfigError(f"cloning.learning_rate must be a positive number, got {shown(cl['learning_rate'])}")
        if "dagger_from" in cl and (not _is_real(cl["dagger_from"]) or not 0 <= cl["dagger_from"] <= 1):
            raise ConfigError(f"cloning.dagger_from must be a number in [0, 1], got {shown(cl['dagger_from'])}")
        if cl.get("timesteps") and cfg.get("residual_scale") is not None:
            raise ConfigError("cloning with residual_scale: a residual policy's action is a correction to the "
                              "reference, it starts at the reference without cloning")

    algorithm = cfg.get("algorithm", "ppo")
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {shown(algorithm)}")
    memory = check_memory_config(cfg.get("memory"), ConfigError)
    stateful = memory["kind"] != "none" or algorithm != "ppo"
    if stateful and (cfg.get("cloning") or {}).get("timesteps"):
        raise ConfigError("cloning with memory or algorithm recurrent_ppo: behaviour cloning trains a memoryless "
                          "policy on single observations (set cloning.timesteps: 0)")
    policy = cfg.get("policy", {}) or {}
    if not isinstance(policy, dict):
        raise ConfigError(f"policy must be a mapping, got {shown(policy)}")
    if policy.get("activation", "tanh") not in ACTIVATIONS:
        raise ConfigError(f"policy.activation must be one of {', '.join(ACTIVATIONS)}, "
                          f"got {shown(policy['activation'])}")
    _check_block("ppo", cfg.get("ppo", {}) or {}, ppo_keywords(algorithm), _PPO_SET_ELSEWHERE)
    _check_block("policy", policy, policy_keywords(algorithm), _POLICY_SET_ELSEWHERE,
                 ours={"activation", "features_extractor", "features_extractor_kwargs"})
    extractor = check_extractor_config(policy)
    arch = policy.get("net_arch")
    if isinstance(arch, list):
        layers = arch
    elif isinstance(arch, dict):
        layers = [n for v in arch.values() for n in (v if isinstance(v, list) else [v])]
    else:
        layers = []
    if any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in layers):
        raise ConfigError(f"policy.net_arch: each layer size must be an integer >= 1, got {shown(arch)}")

    # the scenario with its overrides and the observation mode must load (bad scenario keys are named there)
    try:
        TaskSpec.from_config(cfg)
    except ValueError as exc:
        raise ConfigError(f"scenario {cfg['scenario']!r} with scenario_overrides / obs_mode: {exc}") from None
    mode = TaskSpec.from_config(cfg).obs_mode
    if extractor and mode != "features":
        raise ConfigError(f"policy.features_extractor {policy['features_extractor']!r} reads features observations, "
                          f"but obs_mode is {mode!r} (set obs_mode: features)")
    if extractor and memory["kind"] == "frame_stack":
        raise ConfigError("memory.kind frame_stack with policy.features_extractor: the extractor reads one frame's "
                          "points; give a features policy memory with algorithm: recurrent_ppo")
    if memory["kind"] == "estimator":
        if mode != "features":
            raise ConfigError(f"memory.kind estimator reads features observations, but obs_mode is {mode!r}")
        from .estimator import estimator_folder

        if not (estimator_folder(memory["path"]) / "estimator.pt").is_file():
            raise ConfigError(f"memory.path {memory['path']!r} holds no estimator.pt (train one with "
                              f"python baselines/train_estimator.py)")
    if memory["kind"] == "filter" and mode not in _SUMMARY_MODES:
        raise ConfigError(f"memory.kind filter reads the summary layout (obs_mode {', '.join(_SUMMARY_MODES)}), "
                          f"but obs_mode is {mode!r}")
    return cfg


def train_recipes(path: str | Path | None = None) -> dict[str, str]:
    """The recipes of a PPO config file: block name -> the scenario it trains on (``default`` excluded)."""
    path = Path(path) if path is not None else PPO_CONFIG
    data = _read_config(path)
    return {name: _block_scenario(path, name, block) for name, block in data.items() if name != "default"}


def _read_config(path: Path) -> dict:
    """A PPO config file: its ``default`` block and recipes, each recipe's scenario checked to exist."""
    data = read_yaml(path, ConfigError)
    if not isinstance(data, dict) or not isinstance(data.get("default"), dict):
        raise ConfigError(f"{path}: needs a 'default' block (a mapping of config keys)")
    known = scenario_files()
    for name, block in data.items():
        scenario = name if name == "default" else _block_scenario(path, name, block)
        # a shipped scenario, a YAML file or a registered task id; a block named like no scenario needs scenario:
        if name != "default" and scenario not in known and not scenario.endswith((".yaml", ".yml")) \
                and "/" not in scenario:
            raise ConfigError(f"{path}: the {name!r} block trains on unknown scenario {scenario!r} "
                              f"(scenarios: {', '.join(known)}; or give the block a scenario: key)")
    return data


def _block_scenario(path: Path, name: str, block) -> str:
    """The scenario a block trains on: its ``scenario`` key, else the block's name."""
    if block is None:
        return name
    if not isinstance(block, dict):
        raise ConfigError(f"{path}: the {name!r} block must be a mapping, got {shown(block)}")
    scenario = block.get("scenario", name)
    if not isinstance(scenario, str) or not scenario:
        raise ConfigError(f"{path}: {name}.scenario must be a scenario name, got {shown(scenario)}")
    return scenario


def load_train_config(scenario: str | None = None, path: str | Path | None = None,
                      overrides: dict | None = None, recipe: str | None = None) -> dict:
    """Resolved PPO config: ``default`` block, then the recipe's (or scenario's) block, then ``overrides``.

    A block of ``configs/ppo.yaml`` is a named training *recipe*; its ``scenario`` key
    names the scenario it trains on (default: the block's name), so one scenario can
    have several recipes (``random_leader_segmented: {scenario: random_leader,
    obs_mode: segmented}``).

    * ``recipe`` given: that block (an unknown recipe is a :class:`ConfigError`
      naming it and the recipes there are); ``scenario``, if also given and not
      None, replaces the recipe's scenario.
    * ``recipe`` None: the block named ``scenario`` (default ``random_leader``) if there is one (``{}`` if not),
      as before recipes existed; a block of that name that trains another scenario
      is refused (select it with ``recipe``).

    The resolved config records the block as ``recipe``. ``overrides`` use the
    config's own keys (``{"ppo": {"learning_rate": 1e-4}}``); unknown keys and bad
    values raise :class:`ConfigError` naming them.
    """
    path = Path(path) if path is not None else PPO_CONFIG
    data = _read_config(path)
    if overrides is not None and not isinstance(overrides, collections.abc.Mapping):
        raise ConfigError(f"overrides must be a mapping of config keys, got {shown(overrides)}")
    if recipe is not None:
        if not isinstance(recipe, str) or recipe not in data:
            names = ", ".join(sorted(n for n in data if n != "default")) or "none"
            raise ConfigError(f"unknown recipe {recipe!r} in {path} (recipes: {names})")
        name = recipe
        block_scenario = _block_scenario(path, name, data[name])
        scenario = block_scenario if scenario is None else scenario
    else:
        scenario = "random_leader" if scenario is None else scenario
        if not isinstance(scenario, str) or not scenario:
            raise ConfigError(f"scenario must be a scenario name, got {shown(scenario)}")
        name = scenario
        block_scenario = _block_scenario(path, name, data.get(name))
        if block_scenario != scenario:
            raise ConfigError(f"{path}: the {name!r} block is a recipe for scenario {block_scenario!r}, "
                              f"not {scenario!r}: select it with --recipe {name}")
    block = dict(data.get(name) or {})
    block.pop("scenario", None)
    cfg = merge_overrides(data["default"], block)
    cfg = merge_overrides(cfg, dict(overrides or {}))
    cfg["scenario"] = scenario
    if name in data and name != "default":
        cfg["recipe"] = name
    return check_train_config(cfg)
