"""Evaluate a policy (the reference policy by default) on a scenario over several seeds.

    python -m omniform_env evaluate --scenario v_formation --seeds 3 --out results/v_formation
    python baselines/evaluate.py --scenario v_formation --seeds 3 --out results/v_formation   # the same

Prints the metrics table and writes results.json, config.yaml and Figure-4 style
plots (trajectories.png, image_error.png, commands.png) into --out; ``--video``
adds a video of the first seed's episode (``--out``/rollout.mp4, drawn with NumPy while
that episode runs: a few milliseconds a frame). ``--policy``
is ``reference``, ``filtered_reference``, ``zero``, ``random``, a shipped policy by name
(``ppo_random_leader``, ...), a PPO checkpoint folder (``train``) or an RLlib checkpoint folder
(``baselines/train_rllib.py``, needs ray). A stable-baselines3 pickle folder
(model.zip) or an RLlib checkpoint loads only with ``--trust-pickle``: unpickling runs
any code the files hold. An --out folder that already holds results is refused unless
``--overwrite`` is given.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..env.registration import make
from ..evaluation import (
    POLICIES,
    EvalSettings,
    RolloutRecorder,
    evaluate,
    format_table,
    plot_traces,
    save_results,
    summary_columns,
)
from ..rl import make_policy
from ..rl.checkpoints import shipped_policies
from . import (
    add_override_argument,
    command_parser,
    nonnegative_float,
    nonnegative_int,
    parse_overrides,
    plots_or_note,
    positive_float,
    positive_int,
    prepare_out,
    run,
    seed_count,
)

__all__ = ["main"]


def main(argv: list[str] | None = None) -> dict:
    parser = command_parser("evaluate", __doc__)
    parser.add_argument("--scenario", default="v_formation", help="scenario name, task id or YAML path")
    parser.add_argument("--policy", default="reference",
                        help=f"{', '.join(sorted(POLICIES))}, a shipped policy ({', '.join(shipped_policies())}), "
                             f"or a PPO or RLlib checkpoint folder")
    parser.add_argument("--trust-pickle", action="store_true",
                        help="allow a stable-baselines3 pickle (model.zip) or RLlib checkpoint: loading it runs any "
                             "code its files hold")
    parser.add_argument("--obs-mode", default=None, help="observation mode (default: the scenario's)")
    parser.add_argument("--seeds", type=seed_count, default=3, help="number of seeds")
    parser.add_argument("--seed-start", type=nonnegative_int, default=0)
    parser.add_argument("--transient", type=nonnegative_float, default=EvalSettings.transient,
                        help="[s] metrics 'after the transient' start here")
    parser.add_argument("--settle-tol", type=positive_float, default=EvalSettings.settle_tol)
    parser.add_argument("--out", type=Path, default=Path("results/evaluate"), help="output folder")
    parser.add_argument("--overwrite", action="store_true", help="replace the results an --out folder holds")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--video", type=Path, nargs="?", const=Path("rollout.mp4"), default=None,
                        help="also write a video of the first seed's episode (.mp4, or .gif; video extra): a "
                             "relative path is under --out (default rollout.mp4)")
    parser.add_argument("--video-every", type=positive_int, default=None,
                        help="with --video: a video frame every this many steps (default 10)")
    add_override_argument(parser)
    args = parser.parse_args(argv)
    if args.video_every is not None and args.video is None:
        parser.error("--video-every needs --video (the file to write)")

    env = make(args.scenario, obs_mode=args.obs_mode, **parse_overrides(args.overrides))
    prepare_out(args.out, args.overwrite)  # after the scenario's keys are checked, before any work
    policy = make_policy(args.policy, env, trust_pickle=args.trust_pickle)
    settings = EvalSettings(transient=args.transient, settle_tol=args.settle_tol)
    seeds = range(args.seed_start, args.seed_start + args.seeds)
    recorder = None                                  # the first seed's episode, drawn and encoded as it runs
    if args.video is not None:
        recorder = RolloutRecorder(args.video_every or 10, path=args.video if args.video.is_absolute()
                                   else args.out / args.video)
    results, traces = evaluate(env, policy, seeds, settings, progress=True,
                               desc=f"{args.policy} on {env.scenario.name}", on_step=recorder)
    config = {"scenario": env.scenario.raw, "scenario_source": env.scenario.source, "obs_mode": env.obs_mode,
              "policy": args.policy, "seeds": list(seeds), "settings": results["settings"]}
    print(f"\n{env.scenario.name} ({env.obs_mode} observations), policy '{args.policy}', {args.seeds} seeds")
    print(format_table(summary_columns(results)))
    files = list(save_results(args.out, results, config))
    if not args.no_plots:
        files += plots_or_note(lambda: plot_traces({args.policy: traces}, env, args.out))
    if recorder is not None:
        files.append(recorder.write())
    print("\nwrote " + ", ".join(str(f) for f in files))
    env.close()
    return results


if __name__ == "__main__":
    sys.exit(run(main))
