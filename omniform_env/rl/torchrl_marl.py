"""MAPPO and IPPO through TorchRL on the batched :class:`~omniform_env.env.torchrl.FormationTorchEnv`.

Both share one actor over the followers (parameter sharing, each follower acts on its own
observation) and differ in the critic:

========  ===========================================================================
``mappo`` a centralised critic on the global :meth:`~omniform_env.env.batch.FormationBatch.state`
          ``(7 N + 1,)``: one MLP outputs every follower's value
``ippo``  a decentralised critic: each follower's value from its own observation (shared MLP)
========  ===========================================================================

Training is TorchRL's PPO: ``ClipPPOLoss`` with GAE (``gamma``, ``lmbda``) on rollouts of
``num_worlds`` worlds collected by a ``Collector``. Inputs are standardised with
fixed statistics measured once, before training, on a rollout of random actions (kept in
the networks as buffers, so the checkpoint is the weights alone).

A checkpoint folder (:func:`save_marl_checkpoint`) is plain data: ``policy.pt``, the actor's
``state_dict`` (read back with ``torch.load(weights_only=True)``), and ``marl.json``, the
resolved config (task, algorithm, network sizes, hyper-parameters) and the training record.
:func:`load_marl_checkpoint` rebuilds the actor from them; :meth:`MarlCheckpoint.policy`
is a harness policy (deterministic: the mean action) for
:func:`omniform_env.evaluation.evaluate` and ``compare``.

torch and torchrl are imported where they are used (extra ``torchrl``).
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..env.batch import TaskSpec
from ..env.parallel import FormationEnv
from ..extras import one_torch_thread, require
from ..sim.scenario import CONFIG_DIR, merge_overrides, read_yaml
from .shipped import shipped_dir

__all__ = ["ALGORITHMS", "MARL_DEFAULTS", "MARL_FILE", "WEIGHTS_FILE", "MarlCheckpoint", "MarlPolicy",
           "check_marl_config", "load_marl_config", "train_marl", "save_marl_checkpoint", "load_marl_checkpoint",
           "is_marl_checkpoint"]

ALGORITHMS = ("mappo", "ippo")
MARL_FILE = "marl.json"
WEIGHTS_FILE = "policy.pt"
CONFIG_PATH = CONFIG_DIR / "marl.yaml"


SHIPPED = shipped_dir("pretrained_marl")
"""The shipped MAPPO/IPPO checkpoints, one folder each (``mappo_random_leader``)."""

MARL_DEFAULTS: dict[str, Any] = {
    "algorithm": "mappo",          # mappo: critic on state(); ippo: critic on each follower's observation
    "scenario": "random_leader",
    "obs_mode": None,              # None: the scenario's
    "scenario_overrides": {},
    "num_worlds": 64,
    "total_timesteps": 4_000_000,  # follower-steps (world-steps x followers), as train's
    "max_minutes": None,           # stop earlier at this wall-clock budget
    "seed": 0,
    "torch_threads": 1,
    "rollout_steps": 64,           # steps per world per rollout: a batch of num_worlds x rollout_steps
    "epochs": 10,
    "minibatch_size": 1024,        # world-steps per minibatch
    "learning_rate": 3.0e-4,
    "lr_final": None,              # set: linear decay to this
    "gamma": 0.99,
    "lmbda": 0.95,
    "clip_epsilon": 0.2,
    "entropy_coef": 0.0,
    "critic_coef": 0.5,
    "max_grad_norm": 0.5,
    "reward_scale": 0.1,           # rewards are multiplied by this for the loss (termination_penalty 100)
    "hidden": [64, 64],
    "norm_steps": 200,             # steps of random actions whose statistics standardise the inputs
    "eval_freq": 81920,            # follower-steps between evaluations with the harness (0: at the end only)
    "eval_seeds": 4,
    "eval_seed_start": 1000,       # disjoint from the compare seeds 0..9
}
"""Every key of a MAPPO/IPPO config, with its default (``configs/marl.yaml`` overrides them per recipe)."""


def check_marl_config(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """``cfg`` over :data:`MARL_DEFAULTS`, checked; an unknown key or a bad value raises ``ValueError`` naming it."""
    if not isinstance(cfg, Mapping):
        raise ValueError(f"a MARL config must be a mapping, got {type(cfg).__name__}")
    unknown = [k for k in cfg if k not in MARL_DEFAULTS]
    if unknown:
        raise ValueError(f"unknown MARL config key {unknown[0]!r} (keys: {', '.join(MARL_DEFAULTS)})")
    out = copy.deepcopy(MARL_DEFAULTS)
    out.update(copy.deepcopy(dict(cfg)))
    if out["algorithm"] not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {out['algorithm']!r}")
    ints = {"num_worlds": 1, "total_timesteps": 1, "seed": 0, "torch_threads": 1, "rollout_steps": 1, "epochs": 1,
            "minibatch_size": 1, "norm_steps": 1, "eval_freq": 0, "eval_seeds": 1, "eval_seed_start": 0}
    for key, low in ints.items():
        v = out[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ValueError(f"{key} must be an integer >= {low}, got {v!r}")
    for key in ("learning_rate", "gamma", "lmbda", "clip_epsilon", "critic_coef", "max_grad_norm", "reward_scale"):
        v = out[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"{key} must be a positive number, got {v!r}")
    for key in ("lr_final", "max_minutes"):
        v = out[key]
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0):
            raise ValueError(f"{key} must be None or a positive number, got {v!r}")
    if isinstance(out["entropy_coef"], bool) or not isinstance(out["entropy_coef"], (int, float)) \
            or out["entropy_coef"] < 0:
        raise ValueError(f"entropy_coef must be a number >= 0, got {out['entropy_coef']!r}")
    hidden = out["hidden"]
    if not isinstance(hidden, list) or not hidden or not all(isinstance(h, int) and not isinstance(h, bool)
                                                            and h > 0 for h in hidden):
        raise ValueError(f"hidden must be a non-empty list of positive integers, got {hidden!r}")
    if not isinstance(out["scenario_overrides"], Mapping):
        raise ValueError(f"scenario_overrides must be a mapping, got {out['scenario_overrides']!r}")
    TaskSpec.from_config(out)  # the task must load: an unknown scenario or override names itself
    return out


def load_marl_config(recipe: str = "random_leader", path: str | Path | None = None,
                     **overrides: Any) -> dict[str, Any]:
    """The recipe ``recipe`` of ``configs/marl.yaml`` (or ``path``) over the defaults, then ``overrides``, checked."""
    path = Path(path) if path is not None else CONFIG_PATH
    raw = read_yaml(path) or {}
    if recipe not in raw:
        raise ValueError(f"unknown MARL recipe {recipe!r} in {path} (recipes: {', '.join(raw)})")
    cfg = dict(raw[recipe] or {})
    for key, value in overrides.items():
        if key == "scenario_overrides" and value:
            cfg[key] = merge_overrides(cfg.get(key) or {}, value)
        elif value is not None:
            cfg[key] = value
    return check_marl_config(cfg)


# ---------------------------------------------------------------------- networks


def _networks(cfg: dict, obs_size: int, state_size: int, num_followers: int):
    """The actor network (obs ``(..., F, D)`` -> loc, scale ``(..., F, 2)``) and the critic network of ``cfg``."""
    import torch
    from tensordict.nn import NormalParamExtractor
    from torchrl.modules import MLP, MultiAgentMLP

    class Standardise(torch.nn.Module):
        """``(x - loc) / scale`` with fixed statistics (buffers: saved in the state_dict)."""

        def __init__(self, size: int):
            super().__init__()
            self.register_buffer("loc", torch.zeros(size))
            self.register_buffer("scale", torch.ones(size))

        def forward(self, x):
            return (x - self.loc) / self.scale

    class PerFollower(torch.nn.Module):
        """The critic's ``(..., F)`` values as ``(..., F, 1)``."""

        def forward(self, x):
            return x.unsqueeze(-1)

    depth, cells = len(cfg["hidden"]), cfg["hidden"][0] if len(set(cfg["hidden"])) == 1 else cfg["hidden"]
    mlp = dict(depth=depth, num_cells=cells, activation_class=torch.nn.Tanh)
    actor = torch.nn.Sequential(
        Standardise(obs_size),
        MultiAgentMLP(obs_size, 4, num_followers, centralised=False, share_params=True, **mlp),
        NormalParamExtractor())
    if cfg["algorithm"] == "mappo":
        critic = torch.nn.Sequential(Standardise(state_size), MLP(in_features=state_size, out_features=num_followers,
                                                                  **mlp), PerFollower())
    else:
        critic = torch.nn.Sequential(Standardise(obs_size),
                                     MultiAgentMLP(obs_size, 1, num_followers, centralised=False, share_params=True,
                                                   **mlp))
    return actor, critic


@dataclass
class MarlCheckpoint:
    """A loaded MAPPO/IPPO checkpoint: its folder, its resolved config and record, and the actor network."""

    folder: Path
    config: dict
    record: dict
    actor: Any

    @property
    def kind(self) -> str:
        """The column label: ``"mappo"`` or ``"ippo"``."""
        return self.config["algorithm"]

    def policy(self, env: FormationEnv | None = None) -> MarlPolicy:
        """A harness policy of this checkpoint; ``env`` (optional) must have its observation size and followers."""
        if env is not None:
            D = env.observation_space(env.possible_agents[0]).shape
            if D != (self.record["obs_size"],) or len(env.possible_agents) != self.record["num_followers"]:
                raise ValueError(f"checkpoint {self.folder} was trained on {self.record['num_followers']} followers "
                                 f"with observations ({self.record['obs_size']},); this env has "
                                 f"{len(env.possible_agents)} followers with {D}")
        return MarlPolicy(self.actor, self.record["agents"])


class MarlPolicy:
    """A harness policy: the actor's mean action ``tanh(loc)`` for every live follower, in one forward pass."""

    def __init__(self, actor, agents: list[str]):
        self.actor, self.agents = actor, list(agents)

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        import torch

        if not observations:
            return {}
        first = next(iter(observations.values()))
        obs = np.zeros((len(self.agents), np.shape(first)[-1]), dtype=np.float32)
        for i, a in enumerate(self.agents):  # finished followers' rows stay zero: their actions are dropped
            if a in observations:
                obs[i] = observations[a]
        with one_torch_thread(), torch.inference_mode():
            loc, _ = self.actor(torch.as_tensor(obs)[None])
        action = torch.tanh(loc[0]).numpy()
        return {a: action[i] for i, a in enumerate(self.agents) if a in observations}


def is_marl_checkpoint(folder: str | Path) -> bool:
    """True when ``folder`` holds a MAPPO/IPPO checkpoint (``marl.json`` beside ``policy.pt``)."""
    folder = Path(folder)
    return (folder / MARL_FILE).is_file() and (folder / WEIGHTS_FILE).is_file()


def save_marl_checkpoint(folder: str | Path, actor, cfg: dict, record: dict) -> Path:
    """Write ``policy.pt`` (the actor's state_dict) and ``marl.json`` (config and record) into ``folder``."""
    import torch

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    torch.save(actor.state_dict(), folder / WEIGHTS_FILE)
    (folder / MARL_FILE).write_text(json.dumps({"config": cfg, "record": record}, indent=1, default=float) + "\n")
    return folder


def load_marl_checkpoint(folder: str | Path) -> MarlCheckpoint:
    """Load a MAPPO/IPPO checkpoint folder (``torch.load(weights_only=True)``: plain tensors only)."""
    require("torchrl", "torchrl")
    import torch

    folder = Path(folder)
    if not is_marl_checkpoint(folder):
        raise FileNotFoundError(f"{folder} is not a MAPPO/IPPO checkpoint: it needs {MARL_FILE} and {WEIGHTS_FILE}")
    meta = json.loads((folder / MARL_FILE).read_text())
    cfg, record = check_marl_config(meta["config"]), meta["record"]
    actor, _ = _networks(cfg, record["obs_size"], record["state_size"], record["num_followers"])
    actor.load_state_dict(torch.load(folder / WEIGHTS_FILE, weights_only=True, map_location="cpu"))
    actor.eval()
    return MarlCheckpoint(folder, cfg, record, actor)


# ---------------------------------------------------------------------- training


def _input_statistics(env, steps: int, seed: int):
    """Mean and std of observations and state over ``steps`` steps of uniform random actions (floor 1e-2)."""
    import torch

    env.set_seed(seed)
    td = env.rollout(steps, break_when_any_done=False)
    obs = td["agents", "observation"].reshape(-1, td["agents", "observation"].shape[-1])
    state = td["state"].reshape(-1, td["state"].shape[-1])
    stats = [(x.mean(0), torch.clamp(x.std(0), min=1e-2)) for x in (obs, state)]
    return stats


def _evaluate(actor, cfg: dict, agents: list[str]) -> float:
    """Mean image error after the transient of the actor on the config's evaluation seeds (the harness)."""
    from ..evaluation.harness import evaluate

    task = TaskSpec.from_config(cfg)
    env = FormationEnv(task)
    seeds = range(cfg["eval_seed_start"], cfg["eval_seed_start"] + cfg["eval_seeds"])
    results, _ = evaluate(env, MarlPolicy(actor, agents), seeds)
    env.close()
    s = results["summary"]
    return {"image_error_after_transient": s["image_error_after_transient"]["mean"],
            "success_rate": s["success_rate"]}


def train_marl(cfg: Mapping[str, Any], out: str | Path, log: Callable[[str], None] = print) -> MarlCheckpoint:
    """Train MAPPO or IPPO (``cfg["algorithm"]``) and save the final and the best checkpoint under ``out``.

    ``out/final`` is the last actor, ``out/best`` the one with the lowest evaluation image error
    (the harness on ``eval_seeds`` seeds from ``eval_seed_start``, every ``eval_freq`` follower-steps);
    ``out/marl.json`` beside them is the resolved config and the training curve. Returns ``best``.
    """
    require("torchrl", "torchrl")
    import torch
    from tensordict.nn import TensorDictModule
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    from ..env.torchrl import GROUP, make_torchrl_env

    cfg = check_marl_config(cfg)
    out = Path(out)
    torch.manual_seed(cfg["seed"])
    torch.set_num_threads(cfg["torch_threads"])
    env = make_torchrl_env(TaskSpec.from_config(cfg), cfg["num_worlds"])
    F = env.num_followers
    obs_size = env.observation_spec[GROUP, "observation"].shape[-1]
    state_size = env.observation_spec["state"].shape[-1]
    actor_net, critic_net = _networks(cfg, obs_size, state_size, F)
    (obs_loc, obs_scale), (state_loc, state_scale) = _input_statistics(env, cfg["norm_steps"], cfg["seed"] + 10**6)
    for net in (actor_net, critic_net):
        net[0].loc.copy_(state_loc if net is critic_net and cfg["algorithm"] == "mappo" else obs_loc)
        net[0].scale.copy_(state_scale if net is critic_net and cfg["algorithm"] == "mappo" else obs_scale)

    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
        in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")], spec=env.full_action_spec,
        distribution_class=TanhNormal, distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True, log_prob_key=(GROUP, "sample_log_prob"))
    critic = ValueOperator(critic_net, in_keys=["state"] if cfg["algorithm"] == "mappo" else [(GROUP, "observation")],
                           out_keys=[(GROUP, "state_value")])
    loss = ClipPPOLoss(actor, critic, clip_epsilon=cfg["clip_epsilon"], entropy_coeff=cfg["entropy_coef"],
                       critic_coeff=cfg["critic_coef"], normalize_advantage=True)
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), sample_log_prob=(GROUP, "sample_log_prob"),
                  value=(GROUP, "state_value"), done=(GROUP, "done"), terminated=(GROUP, "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=cfg["gamma"], lmbda=cfg["lmbda"])
    optim = torch.optim.Adam(loss.parameters(), lr=cfg["learning_rate"])

    W = cfg["num_worlds"]
    frames_per_batch = W * cfg["rollout_steps"]
    total_frames = max(frames_per_batch, cfg["total_timesteps"] // F // frames_per_batch * frames_per_batch)
    env.set_seed(cfg["seed"])
    collector = Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=total_frames,
                                  device="cpu")
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch), sampler=SamplerWithoutReplacement(),
                          batch_size=min(cfg["minibatch_size"], frames_per_batch))
    n_batches = total_frames // frames_per_batch
    minibatches = max(1, frames_per_batch // min(cfg["minibatch_size"], frames_per_batch))
    agents = list(env.agent_names)
    record = {"agents": agents, "obs_size": int(obs_size), "state_size": int(state_size), "num_followers": F,
              "curve": [], "best": None}
    start, best = time.monotonic(), math.inf
    lr0, lr1 = cfg["learning_rate"], cfg["lr_final"]

    def save(name: str) -> None:
        save_marl_checkpoint(out / name, actor_net, cfg, dict(record, saved=name))

    for k, data in enumerate(collector):
        if lr1 is not None:
            for group in optim.param_groups:
                group["lr"] = lr1 + (lr0 - lr1) * (1 - k / max(1, n_batches))
        data.set(("next", GROUP, "reward"), data["next", GROUP, "reward"] * cfg["reward_scale"])
        with torch.no_grad():
            loss.value_estimator(data, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        buffer.extend(data.reshape(-1))
        for _ in range(cfg["epochs"]):
            for _ in range(minibatches):
                parts = loss(buffer.sample())
                total = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
                optim.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), cfg["max_grad_norm"])
                optim.step()
        collector.update_policy_weights_()
        steps = (k + 1) * frames_per_batch * F
        minutes = (time.monotonic() - start) / 60
        over_time = cfg["max_minutes"] is not None and minutes >= cfg["max_minutes"]
        last = k + 1 == n_batches or over_time
        point = {"follower_steps": steps, "minutes": round(minutes, 3),
                 "reward": float(data["next", GROUP, "reward"].mean() / cfg["reward_scale"]),
                 "image_error": float(data["next", GROUP, "image_error"].mean())}
        due = cfg["eval_freq"] and steps // cfg["eval_freq"] > (steps - frames_per_batch * F) // cfg["eval_freq"]
        if last or due:
            point.update(_evaluate(actor_net, cfg, agents))
            if point["image_error_after_transient"] < best:
                best = point["image_error_after_transient"]
                record["best"] = dict(point)
                record["curve"].append(point)
                save("best")
            else:
                record["curve"].append(point)
        else:
            record["curve"].append(point)
        log(" ".join(f"{key}={value:.4g}" if isinstance(value, float) else f"{key}={value}"
                     for key, value in point.items()))
        if last:
            break
    collector.shutdown()
    save("final")
    (out / MARL_FILE).write_text(json.dumps({"config": cfg, "record": record}, indent=1, default=float) + "\n")
    return load_marl_checkpoint(out / ("best" if (out / "best").is_dir() else "final"))
