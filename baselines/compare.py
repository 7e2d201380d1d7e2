"""Compare a trained PPO checkpoint with the reference policy (eq. 13) on the same seeds.

    python baselines/compare.py --checkpoint baselines/pretrained/ppo_random_leader \
        --seeds 10 --out results/compare_random_leader
    python baselines/compare.py --checkpoint baselines/pretrained/ppo_random_leader \
        --scenario v_formation --set actuators.limits=true --set actuators.v_max=1.5 \
        --set actuators.omega_max=1.5 --seeds 3 --out results/compare_v_formation

Without --scenario the checkpoint's training scenario (with its scenario overrides)
is used; with --scenario only the --set overrides apply. Prints the side-by-side
table and writes results.json, config.yaml and overlaid plots (trajectories.png,
image_error.png, commands.png: reference solid, PPO dashed) into --out.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from omniform_env import make
from omniform_env.cli import add_override_argument, parse_overrides
from omniform_env.evaluation import (EvalSettings, compare, comparison_columns, format_table, make_policy,
                                     plot_traces, save_results)
from omniform_env.rl.checkpoints import checkpoint_policy, load_checkpoint
from omniform_env.sim.scenario import merge_overrides


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True,
                        help="checkpoint folder (model.zip, config.yaml) or a training run folder (uses final/)")
    parser.add_argument("--scenario", default=None, help="scenario (default: the checkpoint's)")
    parser.add_argument("--obs-mode", default=None, help="observation mode (default: the checkpoint's)")
    parser.add_argument("--seeds", type=int, default=10, help="number of seeds")
    parser.add_argument("--seed-start", type=int, default=0)
    parser.add_argument("--transient", type=float, default=EvalSettings.transient)
    parser.add_argument("--per-follower", action="store_true", help="also one column per follower")
    parser.add_argument("--out", type=Path, default=Path("results/compare"))
    parser.add_argument("--no-plots", action="store_true")
    add_override_argument(parser)
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")

    ck = load_checkpoint(args.checkpoint)
    if args.scenario is None:
        scenario = ck.config["scenario"]
        overrides = merge_overrides(ck.config.get("scenario_overrides") or {}, parse_overrides(args.overrides))
    else:
        scenario, overrides = args.scenario, parse_overrides(args.overrides)
    obs_mode = args.obs_mode or ck.config.get("obs_mode")
    env = make(scenario, obs_mode=obs_mode, **overrides)
    policies = {"reference": make_policy("reference", env), "ppo": checkpoint_policy(ck, env=env)}
    settings = EvalSettings(transient=args.transient)
    seeds = range(args.seed_start, args.seed_start + args.seeds)
    results, traces = compare(env, policies, seeds, settings, progress=True)

    ref = results["reference"]["summary"]["image_error_after_transient"]["mean"]
    ppo = results["ppo"]["summary"]["image_error_after_transient"]["mean"]
    ratio = ppo / ref if ref and math.isfinite(ref) and math.isfinite(ppo) else math.nan
    print(f"\n{env.scenario.name} ({env.obs_mode} observations), checkpoint {ck.folder}, {args.seeds} seeds")
    print(format_table(comparison_columns(results, per_follower=args.per_follower)))
    print(f"ppo / reference, image error after transient: {ratio:.2f}")
    config = {"scenario": env.scenario.raw, "scenario_source": env.scenario.source, "obs_mode": env.obs_mode,
              "checkpoint": str(ck.folder), "checkpoint_config": ck.config, "seeds": list(seeds),
              "settings": results["reference"]["settings"]}
    files = list(save_results(args.out, {"policies": results, "ratio_image_error_after_transient": ratio},
                              config))
    if not args.no_plots:
        files += plot_traces(traces, env, args.out)
    print("\nwrote " + ", ".join(str(f) for f in files))
    env.close()
    return results


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
