"""Train MAPPO (centralised critic on state()) or IPPO through TorchRL on the batched FormationTorchEnv.

    python baselines/train_marl.py --recipe random_leader --out runs/mappo_random_leader
    python baselines/train_marl.py --recipe random_leader_ippo --out runs/ippo_random_leader

A thin front over :func:`omniform_env.rl.torchrl_marl.train_marl`: the recipe's block of
configs/marl.yaml, then the flags. Writes <out>/final/ and <out>/best/ (policy.pt, the actor's
state_dict, and marl.json, what it was trained for) and <out>/marl.json (config and curve).
``python -m omniform_env compare --checkpoint <out>/best`` puts it beside the reference.
Needs the ``torchrl`` extra.
"""

from __future__ import annotations

import sys
from pathlib import Path

from omniform_env.cli import command_parser, nonnegative_int, positive_float, positive_int, run
from omniform_env.rl.torchrl_marl import ALGORITHMS, CONFIG_PATH, load_marl_config, train_marl


def main(argv: list[str] | None = None) -> Path:
    parser = command_parser("train_marl", __doc__)
    parser.add_argument("--recipe", default="random_leader", help="a block of the config (default random_leader)")
    parser.add_argument("--config", type=Path, default=CONFIG_PATH, help="MARL config YAML")
    parser.add_argument("--algorithm", choices=ALGORITHMS, default=None)
    parser.add_argument("--out", type=Path, default=Path("runs/mappo"), help="output folder")
    parser.add_argument("--total-timesteps", type=positive_int, default=None, help="follower-steps")
    parser.add_argument("--max-minutes", type=positive_float, default=None, help="wall-clock budget")
    parser.add_argument("--num-worlds", type=positive_int, default=None)
    parser.add_argument("--seed", type=nonnegative_int, default=None)
    parser.add_argument("--eval-freq", type=nonnegative_int, default=None,
                        help="[follower-steps] periodic evaluation, 0: at the end")
    args = parser.parse_args(argv)
    cfg = load_marl_config(args.recipe, args.config, algorithm=args.algorithm, total_timesteps=args.total_timesteps,
                           max_minutes=args.max_minutes, num_worlds=args.num_worlds, seed=args.seed,
                           eval_freq=args.eval_freq)
    ck = train_marl(cfg, args.out)
    print(f"wrote {args.out / 'final'} and {ck.folder}")
    return ck.folder


if __name__ == "__main__":
    sys.exit(run(main))
