"""Train a parameter-shared PPO policy on a scenario (stable-baselines3 over SB3VecEnv).

    python -m omniform_env train --scenario random_leader --out runs/ppo_random_leader --max-minutes 15
    python baselines/train_ppo.py --scenario random_leader --out runs/ppo_random_leader   # the same
    python -m omniform_env train --recipe random_leader_segmented --out runs/ppo_random_leader_segmented

Hyper-parameters come from configs/ppo.yaml (the `default` block merged with the
scenario's block, or with the block named by --recipe, whose `scenario:` key says what it
trains on); flags override them, `--set` overrides any config key, dotted
(`--set ppo.learning_rate=1e-4 --set scenario_overrides.reward.effort_weight=0.001`).
Writes <out>/final/ and <out>/best/ (policy.pt, normalizer.npz, config.yaml, manifest.json: see
docs/checkpoints.md), each replaced whole when rewritten,
<out>/evaluations.json (periodic evaluations beside the reference policy),
<out>/config.yaml, the resolved config, and with --tensorboard <out>/tensorboard/
(SB3's training curves and the periodic evaluation: eval/image_error, eval/success_rate).
An --out folder that already holds a run is refused unless --overwrite is given; an
init_from that is a stable-baselines3 pickle folder needs --trust-pickle.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..rl.config import PPO_CONFIG, load_train_config
from ..sim.scenario import merge_overrides
from . import command_parser, nonnegative_int, parse_overrides, positive_float, positive_int, prepare_out, run

__all__ = ["main"]


def main(argv: list[str] | None = None) -> Path:
    from ..rl.training import train

    parser = command_parser("train", __doc__)
    parser.add_argument("--scenario", default=None,
                        help="scenario name: trains with the config's block of that name, if any "
                             "(default random_leader; with --recipe: train that recipe on this scenario)")
    parser.add_argument("--recipe", default=None,
                        help="a named block of the config (its scenario: key, default its name)")
    parser.add_argument("--config", type=Path, default=PPO_CONFIG, help="PPO config YAML")
    parser.add_argument("--out", type=Path, default=Path("runs/ppo"), help="output folder")
    parser.add_argument("--overwrite", action="store_true", help="replace the run an --out folder holds")
    parser.add_argument("--trust-pickle", action="store_true",
                        help="allow an init_from that is a stable-baselines3 pickle folder (model.zip): loading it "
                             "runs any code its files hold")
    parser.add_argument("--total-timesteps", type=positive_int, default=None)
    parser.add_argument("--max-minutes", type=positive_float, default=None, help="wall-clock budget")
    parser.add_argument("--seed", type=nonnegative_int, default=None)
    parser.add_argument("--num-worlds", type=positive_int, default=None)
    parser.add_argument("--eval-freq", type=nonnegative_int, default=None,
                        help="[steps] periodic evaluation, 0: at the end")
    parser.add_argument("--tensorboard", action="store_true", help="write tensorboard logs into <out>/tensorboard")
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
    cfg = load_train_config(args.scenario, args.config, overrides, recipe=args.recipe)
    prepare_out(args.out, args.overwrite, produces=("config.yaml", "evaluations.json", "final", "best"))
    final = train(cfg, args.out, progress=not args.no_progress, trust_pickle=args.trust_pickle)
    print(f"wrote {final} (and {args.out / 'best'}, {args.out / 'evaluations.json'})")
    return final


if __name__ == "__main__":
    sys.exit(run(main))
