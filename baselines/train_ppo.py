"""Train a parameter-shared PPO policy on a scenario (stable-baselines3 over SB3VecEnv).

    python baselines/train_ppo.py --scenario random_leader --out runs/ppo_random_leader \
        --max-minutes 15

Hyper-parameters come from configs/ppo.yaml (the `default` block merged with the
scenario's block); flags override them, `--set` overrides any config key, dotted
(`--set ppo.learning_rate=1e-4 --set scenario_overrides.reward.effort_weight=0.001`).
Writes <out>/final/ and <out>/best/ (model.zip, vecnormalize.pkl, config.yaml),
<out>/evaluations.json (periodic evaluations beside the reference policy) and
<out>/config.yaml, the resolved config.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from omniform_env.cli import parse_overrides
from omniform_env.sim.scenario import merge_overrides
from omniform_env.rl.training import PPO_CONFIG, load_train_config, train


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="random_leader", help="scenario name (a key of the config)")
    parser.add_argument("--config", type=Path, default=PPO_CONFIG, help="PPO config YAML")
    parser.add_argument("--out", type=Path, default=Path("runs/ppo"), help="output folder")
    parser.add_argument("--total-timesteps", type=int, default=None)
    parser.add_argument("--max-minutes", type=float, default=None, help="wall-clock budget")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--num-worlds", type=int, default=None)
    parser.add_argument("--eval-freq", type=int, default=None, help="[steps] periodic evaluation, 0: at the end")
    parser.add_argument("--tensorboard", action="store_true", help="write tensorboard logs into <out>")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config key, dotted, value in YAML; repeatable")
    args = parser.parse_args(argv)

    flags = {"total_timesteps": args.total_timesteps, "max_minutes": args.max_minutes, "seed": args.seed,
             "num_worlds": args.num_worlds, "tensorboard": True if args.tensorboard else None}
    overrides = {k: v for k, v in flags.items() if v is not None}
    if args.eval_freq is not None:
        overrides["eval"] = {"freq": args.eval_freq}
    overrides = merge_overrides(overrides, parse_overrides(args.overrides))
    cfg = load_train_config(args.scenario, args.config, overrides)
    final = train(cfg, args.out, progress=not args.no_progress)
    print(f"wrote {final} (and {args.out / 'best'}, {args.out / 'evaluations.json'})")
    return final


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
