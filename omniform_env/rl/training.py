"""PPO training with parameter sharing over a :class:`~omniform_env.env.batch.FormationBatch` (stable-baselines3).

Library functions behind ``baselines/train_ppo.py`` and ``baselines/compare.py``:

* :func:`load_train_config` (:mod:`.config`): ``configs/ppo.yaml`` (``default``
  merged with the scenario's block) plus overrides, validated key by key.
* :func:`train`: builds the :class:`~omniform_env.rl.vec_env.SB3VecEnv` (optionally
  under ``VecNormalize``), optionally clones the reference first (the ``cloning``
  block, :mod:`.cloning`), runs PPO with a progress bar and periodic evaluation
  against the reference policy, and writes checkpoints.

Checkpoints are written and read by :mod:`.checkpoints`.
stable-baselines3 and torch are imported inside the functions (extra ``train``).
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium
import yaml

from ..env.batch import TaskSpec
from ..evaluation.harness import EvalSettings, ZeroPolicy, evaluate
from ..evaluation.reports import jsonable
from ..extras import require
from ..policies.reference import FeedbackLinearizationPolicy
from .checkpoints import LinearSchedule, SB3Policy, checkpoint_env, policy_kwargs, save_checkpoint, sb3_policy
from .config import PPO_CONFIG, ConfigError, algorithm_classes, check_train_config, load_train_config
from .vec_env import make_sb3_vec_env

__all__ = [
    "PPO_CONFIG",
    "ConfigError",
    "load_train_config",
    "check_train_config",
    "make_training_env",
    "build_model",
    "warm_start",
    "PeriodicEvaluation",
    "train",
]

def make_training_env(cfg: dict, num_worlds: int | None = None):
    """The :class:`~omniform_env.rl.vec_env.SB3VecEnv` of ``cfg``, under ``VecNormalize`` if configured."""
    venv = make_sb3_vec_env(TaskSpec.from_config(cfg), num_worlds or cfg["num_worlds"],
                            residual_scale=cfg.get("residual_scale"), memory=cfg.get("memory"))
    norm = cfg.get("normalize", {})
    if norm.get("obs") or norm.get("reward"):
        from stable_baselines3.common.vec_env import VecNormalize

        venv = VecNormalize(venv, norm_obs=bool(norm.get("obs")), norm_reward=bool(norm.get("reward")),
                            clip_obs=float(norm.get("clip_obs", 10.0)), gamma=cfg["ppo"].get("gamma", 0.99))
    return venv


def build_model(cfg: dict, venv, tensorboard_log: str | None = None):
    """A fresh ``PPO`` (or sb3-contrib's ``RecurrentPPO``: ``algorithm``) on ``venv`` from ``cfg``, seeded."""
    require("stable_baselines3", "train")
    import torch

    algorithm = cfg.get("algorithm", "ppo")
    cls = algorithm_classes(algorithm)[0]
    policy = "MlpLstmPolicy" if algorithm == "recurrent_ppo" else "MlpPolicy"
    if isinstance(venv.observation_space, gymnasium.spaces.Dict):   # obs_mode image: the image and the header
        policy = policy.replace("Mlp", "MultiInput")                # SB3's CombinedExtractor (NatureCNN on the image)

    torch.set_num_threads(int(cfg.get("torch_threads", 1)))
    kwargs = policy_kwargs(cfg)
    ppo = dict(cfg.get("ppo", {}))
    if cfg.get("lr_final") is not None:  # linear decay over total_timesteps, for a precise final policy
        lr0, lr1 = float(ppo.get("learning_rate", 3e-4)), float(cfg["lr_final"])
        ppo["learning_rate"] = LinearSchedule(lr0, lr1)
    ppo.setdefault("verbose", 0)
    try:
        return cls(policy, venv, seed=cfg["seed"], device=cfg.get("device", "cpu"),
                   policy_kwargs=kwargs, tensorboard_log=tensorboard_log, **ppo)
    except AssertionError as exc:  # SB3 checks some values (n_steps * worlds vs batch_size, ...) by assert
        raise ConfigError(f"stable-baselines3 refused the ppo block: {exc}") from None


def warm_start(model, venv, folder: str | Path, trust_pickle: bool = False) -> None:
    """Start ``model`` (and ``venv``'s ``VecNormalize`` statistics) from the checkpoint in ``folder`` (``init_from``).

    The checkpoint must have the same observation size and policy architecture
    (same parameter names and shapes), else :class:`ConfigError` names the first
    difference. Its observation statistics are copied when both runs normalise
    observations (they keep updating in training); the return statistics are not,
    since they belong to the checkpoint's reward, which the recipe may change. A pickle
    checkpoint needs ``trust_pickle`` (:func:`~omniform_env.rl.checkpoints.load_checkpoint`).
    """
    from .checkpoints import load_checkpoint

    path = Path(folder)
    if not path.is_absolute() and not path.exists():  # a repository path, from any working directory
        path = PPO_CONFIG.parents[1] / path
    ck = load_checkpoint(path, trust_pickle=trust_pickle)
    if ck.model.observation_space.shape != model.observation_space.shape:
        raise ConfigError(f"init_from {folder}: trained on observations of shape {ck.model.observation_space.shape}, "
                          f"this run's are {model.observation_space.shape}")
    src, dst = ck.model.policy.state_dict(), model.policy.state_dict()
    for name, tensor in dst.items():
        if name not in src or src[name].shape != tensor.shape:
            raise ConfigError(f"init_from {folder}: its policy has no parameter {name} of shape {tuple(tensor.shape)} "
                              f"(another policy block?)")
    model.policy.load_state_dict(src)
    if ck.normalizer is not None and ck.normalizer.norm_obs and getattr(venv, "norm_obs", False):
        venv.obs_rms = copy.deepcopy(ck.normalizer.obs_rms)


def _score(results: dict) -> dict:
    s = results["summary"]
    return {"image_error_after_transient": s["image_error_after_transient"]["mean"],
            "world_error_after_transient": s["world_error_after_transient"]["mean"],
            "success_rate": s["success_rate"], "terminations": sum(s["terminations"].values())}


class PeriodicEvaluation:
    """Training-time evaluation: the model on fixed seeds beside the reference policy (eq. 13).

    Built once per run (it evaluates the reference on the ``eval`` block's seeds
    then); each call evaluates the model's deterministic policy, appends its
    score to :attr:`history` (written to ``out/evaluations.json``), logs it to the
    model's logger (TensorBoard: ``eval/image_error_after_transient``,
    ``eval/success_rate``, ``eval/ratio_to_reference``, ... beside the reference's)
    and saves ``out/best/`` when the score is the best so far: success rate first,
    then mean image error after the transient. On ``image`` observations, which eq. (13) cannot
    read, the baseline is the zero-action policy (``reference_policy: zero`` in the history).
    """

    def __init__(self, cfg: dict, model, venv, out: Path, log: Callable[[str], None] = print):
        ev = cfg.get("eval", {})
        self.cfg, self.model, self.venv, self.out, self.log = cfg, model, venv, out, log
        self.settings = EvalSettings(transient=float(ev.get("transient", EvalSettings.transient)))
        first = int(ev.get("seed_start", 1000))
        self.seeds = list(range(first, first + int(ev.get("seeds", 4))))
        self.env = checkpoint_env(cfg)
        try:
            baseline, self.baseline = FeedbackLinearizationPolicy(self.env), "reference"
        except ValueError:  # eq. (13) reads no camera images (obs_mode image): the baseline is zero actions
            baseline, self.baseline = ZeroPolicy(), "zero"
        reference, _ = evaluate(self.env, baseline, self.seeds, self.settings)
        self.reference = _score(reference)
        log(f"{self.baseline} policy on eval seeds {self.seeds[0]}..{self.seeds[-1]}: image error after transient "
            f"{self.reference['image_error_after_transient']:.3e}, success {self.reference['success_rate']:.2f}")
        self.history = {"reference": self.reference, "seeds": self.seeds, "evaluations": []}
        if self.baseline != "reference":
            self.history["reference_policy"] = self.baseline
        self._best = (math.inf, math.inf)

    def policy(self) -> SB3Policy:
        """The model as a harness policy, with the run's normaliser, residual reference and memory."""
        return sb3_policy(self.model, self.venv if hasattr(self.venv, "obs_rms") else None, self.cfg, self.env)

    def __call__(self) -> dict:
        res, _ = evaluate(self.env, self.policy(), self.seeds, self.settings)
        score = dict(_score(res), timesteps=int(self.model.num_timesteps))
        err = score["image_error_after_transient"]
        ratio = (err / self.reference["image_error_after_transient"]
                 if err is not None and math.isfinite(err) else math.nan)
        score["ratio_to_reference"] = ratio
        self.history["evaluations"].append(score)
        self.write()
        self.record(score)
        self.log(f"[{score['timesteps']:>9d} steps] image error after transient {err:.3e} "
                 f"({ratio:.2f} x reference), success {score['success_rate']:.2f}, "
                 f"terminations {score['terminations']}")
        key = (1.0 - score["success_rate"], err if math.isfinite(err) else math.inf)
        if key < self._best:
            self._best = key
            save_checkpoint(self.model, self.venv, self.cfg, self.out / "best", extra={"evaluation": score})
        return score

    def record(self, score: dict, dump: bool = False) -> None:
        """Log ``score`` to the model's logger (TensorBoard with ``tensorboard: true``) under ``eval/``.

        SB3 writes the records at its next dump (after each rollout); ``dump`` (or
        :meth:`flush`) writes them now, as after training.
        """
        logger = getattr(self.model, "_logger", None)
        if logger is None:
            return
        for key in ("image_error_after_transient", "world_error_after_transient", "success_rate", "terminations",
                    "ratio_to_reference"):
            value = score.get(key)
            if value is not None and math.isfinite(value):
                logger.record(f"eval/{key}", float(value))
        for key in ("image_error_after_transient", "success_rate"):
            logger.record(f"eval/reference_{key}", float(self.reference[key]))
        if dump:
            self.flush()

    def flush(self) -> None:
        """Write the logger's pending records (the last evaluation's included) at the current step."""
        logger = getattr(self.model, "_logger", None)
        if logger is not None:
            logger.dump(int(self.model.num_timesteps))

    def write(self) -> None:
        (self.out / "evaluations.json").write_text(json.dumps(jsonable(self.history), indent=2))


def _training_callback(cfg: dict, evaluation: PeriodicEvaluation, start: float, progress: bool,
                       log: Callable[[str], None]):
    """SB3 callback: progress bar, periodic evaluation and checkpoints, the ``max_minutes`` budget."""
    from stable_baselines3.common.callbacks import BaseCallback

    total = int(cfg["total_timesteps"])
    freq = int(cfg.get("eval", {}).get("freq", 0) or 0)
    ck_freq = int(cfg.get("checkpoint_freq", 0) or 0)
    max_minutes = cfg.get("max_minutes")

    class Periodic(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = None
            self.next_eval = freq if freq > 0 else math.inf
            self.next_ck = ck_freq if ck_freq > 0 else math.inf
            if progress:
                try:
                    from tqdm import tqdm

                    self.bar = tqdm(total=total, unit="step", desc="PPO", smoothing=0.1, mininterval=2.0)
                except ImportError:
                    self.bar = None

        def _on_step(self) -> bool:
            if self.bar is not None:
                self.bar.update(self.training_env.num_envs)
            if self.num_timesteps >= self.next_eval:
                self.next_eval += freq
                evaluation()
            if self.num_timesteps >= self.next_ck:
                self.next_ck += ck_freq
                save_checkpoint(self.model, evaluation.venv, cfg, evaluation.out / f"step_{self.num_timesteps}")
            if max_minutes is not None and time.monotonic() - start > 60.0 * float(max_minutes):
                log(f"stopping at the {max_minutes} min budget ({self.num_timesteps} steps)")
                return False
            return True

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    return Periodic()


def train(cfg: dict, out_dir: str | Path, progress: bool = True, log: Callable[[str], None] = print,
          trust_pickle: bool = False) -> Path:
    """Train PPO as configured; returns the folder of the final checkpoint (``out_dir/final``).

    Writes ``out_dir/final/`` and ``out_dir/best/`` (best periodic evaluation by
    mean image error after the transient, failures ranked last), optional
    ``out_dir/step_<n>/``, ``out_dir/config.yaml`` and ``out_dir/evaluations.json``
    (every periodic evaluation beside the reference policy's metrics on the same seeds).
    Checkpoints are written by :func:`~omniform_env.rl.checkpoints.save_checkpoint`
    (safe format, atomic); ``trust_pickle`` lets ``init_from`` be a pickle folder.
    """
    require("stable_baselines3", "train")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    tb = None
    if cfg.get("tensorboard"):
        require("tensorboard", "train")  # SB3 writes the logs through torch's SummaryWriter
        tb = str(out / "tensorboard")
    venv = make_training_env(cfg)
    model = build_model(cfg, venv, tensorboard_log=tb)
    if cfg.get("init_from"):
        warm_start(model, venv, cfg["init_from"], trust_pickle=trust_pickle)
    evaluation = PeriodicEvaluation(cfg, model, venv, out, log)
    if cfg.get("init_from") and int((cfg.get("eval") or {}).get("freq", 0) or 0) > 0:
        started = evaluation()  # the warm start before any update (timesteps 0): best/ may stay it
        log(f"warm start: {started['ratio_to_reference']:.2f} x reference")

    start = time.monotonic()
    if (cfg.get("cloning") or {}).get("timesteps"):  # the actor starts as a clone of the reference (eq. 13)
        from .cloning import clone_reference

        cloned = clone_reference(model, cfg, log)
        evaluation.history["cloning"] = cloned
        cloned_score = evaluation()  # the clone, before any PPO update (timesteps 0)
        log(f"cloned policy: {cloned_score['ratio_to_reference']:.2f} x reference")
    model.learn(total_timesteps=int(cfg["total_timesteps"]),
                callback=_training_callback(cfg, evaluation, start, progress, log), progress_bar=False)
    last = evaluation.history["evaluations"][-1:]
    # the final evaluation, unless the periodic one just ran at this very step
    final_score = last[0] if last and last[0]["timesteps"] == int(model.num_timesteps) else evaluation()
    evaluation.flush()
    evaluation.history["wall_seconds"] = time.monotonic() - start
    evaluation.write()
    final = save_checkpoint(model, venv, cfg, out / "final",
                            extra={"evaluation": final_score, "wall_seconds": evaluation.history["wall_seconds"]})
    evaluation.env.close()
    venv.close()
    return final
