"""Stepping speed of the simulator core and of the RL adapters (figures only, nothing passes or fails).

    python baselines/benchmark_env.py --scenario random_leader --worlds 1 8 32 128 --steps 400 --ppo

Prints, for each batch size W: FormationBatch steps/s and follower-steps/s
(W * F per step), the same through SB3VecEnv, and with --ppo the end-to-end
PPO throughput (collection + update, configs/ppo.yaml's settings) for 1 and 2
torch threads.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from omniform_env import FormationBatch
from omniform_env.policies import FeedbackLinearizationPolicy


def time_batch(scenario: str, num_worlds: int, steps: int) -> float:
    """Seconds per FormationBatch.step (reference-policy actions, autoreset off)."""
    batch = FormationBatch(scenario, num_worlds)
    obs = batch.reset(seed=0)
    policy = FeedbackLinearizationPolicy(batch)
    actions = policy.act(obs)
    start = time.perf_counter()
    for _ in range(steps):
        obs, *_ = batch.step(actions)
    return (time.perf_counter() - start) / steps


def time_vec_env(scenario: str, num_worlds: int, steps: int) -> float:
    """Seconds per SB3VecEnv.step (with autoreset, infos and float32 conversion)."""
    from omniform_env.wrappers import make_sb3_vec_env

    venv = make_sb3_vec_env(scenario, num_worlds)
    venv.reset(seed=0)
    actions = np.zeros((venv.num_envs, 2), dtype=np.float32)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(actions)
    return (time.perf_counter() - start) / steps


def time_ppo(scenario: str, threads: int, timesteps: int) -> float:
    """End-to-end PPO follower-steps per second with ``threads`` torch threads."""
    from omniform_env.training import build_model, load_train_config, make_training_env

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
    args = parser.parse_args(argv)
    F = FormationBatch(args.scenario, 1).num_followers
    figures = {}
    print(f"{args.scenario}: {F} followers, {args.steps} steps per measurement")
    print(f"{'W':>5} {'batch steps/s':>14} {'follower-steps/s':>17} {'SB3VecEnv f-steps/s':>20}")
    for W in args.worlds:
        tb, tv = time_batch(args.scenario, W, args.steps), time_vec_env(args.scenario, W, args.steps)
        figures[W] = {"batch_steps_per_s": 1 / tb, "follower_steps_per_s": W * F / tb,
                      "vec_env_follower_steps_per_s": W * F / tv}
        print(f"{W:>5} {1 / tb:>14.0f} {W * F / tb:>17.0f} {W * F / tv:>20.0f}")
    if args.ppo:
        for threads in (1, 2):
            rate = time_ppo(args.scenario, threads, args.ppo_timesteps)
            figures[f"ppo_threads_{threads}"] = rate
            print(f"PPO end to end, {threads} torch thread(s): {rate:.0f} follower-steps/s")
    return figures


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
