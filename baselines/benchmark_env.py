"""Stepping speed of the simulator core and of the RL adapters (figures only, nothing passes or fails).

    python baselines/benchmark_env.py --scenario random_leader --worlds 1 8 32 128 --steps 400 --ppo \
        --out results/benchmark_env

Prints, for each batch size W: FormationBatch steps/s and follower-steps/s
(W * F per step), the same through SB3VecEnv, and with --ppo the end-to-end
PPO throughput (collection + update, configs/ppo.yaml's settings) for 1 and 2
torch threads. ``--obs-mode`` times another observation mode. With ``--out`` the
figures are saved as results.json together with the resolved settings and the
machine they were measured on.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from omniform_env import FormationBatch
from omniform_env.policies import FeedbackLinearizationPolicy


def time_batch(scenario: str, num_worlds: int, steps: int, obs_mode: str | None = None) -> float:
    """Seconds per FormationBatch.step (reference-policy actions, autoreset off)."""
    batch = FormationBatch(scenario, num_worlds, obs_mode)
    obs = batch.reset(seed=0)
    policy = FeedbackLinearizationPolicy(batch)
    actions = policy.act(obs)
    start = time.perf_counter()
    for _ in range(steps):
        obs, *_ = batch.step(actions)
    return (time.perf_counter() - start) / steps


def time_vec_env(scenario: str, num_worlds: int, steps: int, obs_mode: str | None = None) -> float:
    """Seconds per SB3VecEnv.step (with autoreset, infos and float32 conversion)."""
    from omniform_env.rl import make_sb3_vec_env

    venv = make_sb3_vec_env(scenario, num_worlds, obs_mode=obs_mode)
    venv.reset(seed=0)
    actions = np.zeros((venv.num_envs, 2), dtype=np.float32)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(actions)
    return (time.perf_counter() - start) / steps


def time_ppo(scenario: str, threads: int, timesteps: int) -> float:
    """End-to-end PPO follower-steps per second with ``threads`` torch threads."""
    from omniform_env.rl.training import build_model, load_train_config, make_training_env

    cfg = load_train_config(scenario, overrides={"torch_threads": threads})
    venv = make_training_env(cfg)
    model = build_model(cfg, venv)
    start = time.perf_counter()
    model.learn(timesteps)
    return model.num_timesteps / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="random_leader")
    parser.add_argument("--worlds", type=int, nargs="+", default=[1, 8, 32, 128])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--ppo", action="store_true", help="also time PPO end to end")
    parser.add_argument("--ppo-timesteps", type=int, default=65536)
    parser.add_argument("--obs-mode", default=None, help="observation mode (default: the scenario's)")
    parser.add_argument("--out", type=Path, default=None, help="folder for results.json")
    args = parser.parse_args(argv)
    probe = FormationBatch(args.scenario, 1, args.obs_mode)
    F = probe.num_followers
    figures = {}
    print(f"{args.scenario} ({probe.obs_mode}): {F} followers, {args.steps} steps per measurement")
    print(f"{'W':>5} {'batch steps/s':>14} {'follower-steps/s':>17} {'SB3VecEnv f-steps/s':>20}")
    for W in args.worlds:
        tb = time_batch(args.scenario, W, args.steps, args.obs_mode)
        tv = time_vec_env(args.scenario, W, args.steps, args.obs_mode)
        figures[W] = {"batch_steps_per_s": 1 / tb, "follower_steps_per_s": W * F / tb,
                      "vec_env_follower_steps_per_s": W * F / tv}
        print(f"{W:>5} {1 / tb:>14.0f} {W * F / tb:>17.0f} {W * F / tv:>20.0f}")
    if args.ppo:
        for threads in (1, 2):
            rate = time_ppo(args.scenario, threads, args.ppo_timesteps)
            figures[f"ppo_threads_{threads}"] = rate
            print(f"PPO end to end, {threads} torch thread(s): {rate:.0f} follower-steps/s")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        config = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        config.update(obs_mode=probe.obs_mode, scenario_config=probe.scenario.raw)
        machine = {"python": platform.python_version(), "numpy": np.__version__, "cpus": os.cpu_count(),
                   "platform": platform.platform()}
        path = args.out / "results.json"
        path.write_text(json.dumps({"config": config, "machine": machine,
                                    "figures": {str(k): v for k, v in figures.items()}}, indent=2))
        print(f"wrote {path}")
    return figures


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
