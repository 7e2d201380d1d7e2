"""Evaluate a policy (the reference policy by default) on a scenario over several seeds.

    python baselines/evaluate.py --scenario v_formation --seeds 3 --out results/v_formation

Prints the metrics table and writes results.json, config.yaml and Figure-4 style
plots (trajectories.png, image_error.png, commands.png) into --out.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from omniform_env import make
from omniform_env.cli import add_override_argument, parse_overrides
from omniform_env.evaluation import (POLICIES, EvalSettings, evaluate, format_table, plot_traces, save_results,
                                     summary_columns)
from omniform_env.rl import make_policy


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="v_formation", help="scenario name, task id or YAML path")
    parser.add_argument("--policy", default="reference",
                        help=f"{', '.join(sorted(POLICIES))}, or a PPO checkpoint folder (see train_ppo.py)")
    parser.add_argument("--obs-mode", default=None, help="observation mode (default: the scenario's)")
    parser.add_argument("--seeds", type=int, default=3, help="number of seeds")
    parser.add_argument("--seed-start", type=int, default=0)
    parser.add_argument("--transient", type=float, default=EvalSettings.transient,
                        help="[s] metrics 'after the transient' start here")
    parser.add_argument("--settle-tol", type=float, default=EvalSettings.settle_tol)
    parser.add_argument("--out", type=Path, default=Path("results/evaluate"), help="output folder")
    parser.add_argument("--no-plots", action="store_true")
    add_override_argument(parser)
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")

    env = make(args.scenario, obs_mode=args.obs_mode, **parse_overrides(args.overrides))
    policy = make_policy(args.policy, env)
    settings = EvalSettings(transient=args.transient, settle_tol=args.settle_tol)
    seeds = range(args.seed_start, args.seed_start + args.seeds)
    results, traces = evaluate(env, policy, seeds, settings, progress=True, desc=f"{args.policy} on {env.scenario.name}")
    config = {"scenario": env.scenario.raw, "scenario_source": env.scenario.source, "obs_mode": env.obs_mode,
              "policy": args.policy, "seeds": list(seeds), "settings": results["settings"]}
    print(f"\n{env.scenario.name} ({env.obs_mode} observations), policy '{args.policy}', {args.seeds} seeds")
    print(format_table(summary_columns(results)))
    files = list(save_results(args.out, results, config))
    if not args.no_plots:
        files += plot_traces({args.policy: traces}, env, args.out)
    print("\nwrote " + ", ".join(str(f) for f in files))
    env.close()
    return results


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
