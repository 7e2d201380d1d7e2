"""Compare trained checkpoints with the reference policy (eq. 13) on the same seeds.

    python -m omniform_env compare --checkpoint baselines/pretrained/ppo_random_leader \
        --seeds 10 --out results/compare_random_leader
    python -m omniform_env compare --checkpoint ppo_random_leader baselines/pretrained_marl/mappo_random_leader \
        --also filtered_reference --seeds 10 --out results/compare_ppo_mappo
    python -m omniform_env compare --checkpoint baselines/pretrained/ppo_random_leader \
        --scenario v_formation --set actuators.limits=true --set actuators.v_max=1.5 \
        --set actuators.omega_max=1.5 --seeds 3 --out results/compare_v_formation

(``python baselines/compare.py`` runs the same.) The checkpoint is a shipped policy by
name (``--checkpoint ppo_random_leader``), a PPO folder (manifest.json, policy.pt,
config.yaml, written by ``train``), a MAPPO/IPPO folder (policy.pt, marl.json) written by
``baselines/train_marl.py`` (needs torchrl), or, with ``--trust-pickle`` (unpickling runs any
code the files hold), a stable-baselines3 pickle folder (model.zip) or an RLlib checkpoint
written by ``baselines/train_rllib.py`` (needs ray). Without --scenario the checkpoint's
training scenario (with its scenario overrides) is used; with --scenario only the
--set overrides apply. Several checkpoints (one column each, named ``kind:folder``) and
``--also`` named policies (``filtered_reference``) run beside the reference on the same
seeds. Prints the side-by-side table and writes results.json,
config.yaml and overlaid plots (trajectories.png, image_error.png, commands.png:
reference solid, the checkpoint dashed) into --out; a folder that already holds
results is refused unless ``--overwrite`` is given. On ``image`` observations, which eq. (13)
cannot read, the baseline column is zero actions (``zero``; config.yaml's ``baseline``).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..env.registration import make
from ..evaluation import (
    POLICIES,
    EvalSettings,
    compare,
    comparison_columns,
    format_table,
    make_policy,
    paired_difference,
    plot_traces,
    save_results,
)
from ..rl.checkpoints import checkpoint_policy, load_any_checkpoint, resolve_checkpoint
from ..sim.scenario import merge_overrides
from . import (
    add_override_argument,
    command_parser,
    nonnegative_float,
    nonnegative_int,
    parse_overrides,
    plots_or_note,
    prepare_out,
    run,
    seed_count,
)

__all__ = ["main"]


def main(argv: list[str] | None = None) -> dict:
    parser = command_parser("compare", __doc__)
    parser.add_argument("--checkpoint", required=True, nargs="+",
                        help="one or more: a shipped policy's name, a checkpoint folder (PPO, MAPPO/IPPO or RLlib) "
                             "or a training run folder; the first sets the default scenario and observation mode")
    parser.add_argument("--also", nargs="+", default=[], choices=[p for p in POLICIES if p != "reference"],
                        metavar="POLICY", help="named policies to add as columns (e.g. filtered_reference)")
    parser.add_argument("--trust-pickle", action="store_true",
                        help="allow a stable-baselines3 pickle (model.zip) or RLlib checkpoint: loading it runs any "
                             "code its files hold")
    parser.add_argument("--scenario", default=None, help="scenario (default: the checkpoint's)")
    parser.add_argument("--obs-mode", default=None, help="observation mode (default: the checkpoint's)")
    parser.add_argument("--seeds", type=seed_count, default=10, help="number of seeds")
    parser.add_argument("--seed-start", type=nonnegative_int, default=0)
    parser.add_argument("--transient", type=nonnegative_float, default=EvalSettings.transient)
    parser.add_argument("--per-follower", action="store_true", help="also one column per follower")
    parser.add_argument("--out", type=Path, default=Path("results/compare"))
    parser.add_argument("--overwrite", action="store_true", help="replace the results an --out folder holds")
    parser.add_argument("--no-plots", action="store_true")
    add_override_argument(parser)
    args = parser.parse_args(argv)

    loaded = []
    for name in args.checkpoint:
        marl = _marl_checkpoint(name)  # a MAPPO/IPPO folder (policy.pt, marl.json), else None
        loaded.append((marl, marl or load_any_checkpoint(resolve_checkpoint(name), trust_pickle=args.trust_pickle)))
    ck = loaded[0][1]
    if args.scenario is None:
        scenario = ck.config["scenario"]
        overrides = merge_overrides(ck.config.get("scenario_overrides") or {}, parse_overrides(args.overrides))
    else:
        scenario, overrides = args.scenario, parse_overrides(args.overrides)
    obs_mode = args.obs_mode or ck.config.get("obs_mode")
    env = make(scenario, obs_mode=obs_mode, **overrides)
    prepare_out(args.out, args.overwrite)  # after the checkpoint and the scenario are checked, before any work
    try:
        policies = {"reference": make_policy("reference", env)}
    except ValueError as exc:  # eq. (13) reads no camera images (obs_mode image): the baseline is zero actions
        print(f"the reference policy cannot act on {env.obs_mode} observations ({exc}); the baseline is zero actions")
        policies = {"zero": make_policy("zero", env)}
    baseline = next(iter(policies))
    for name in args.also:
        policies[name] = make_policy(name, env)
    labels = []
    for marl, c in loaded:  # a column per checkpoint: its kind, and its folder's name when there are several
        label = c.kind if len(loaded) == 1 else f"{c.kind}:{Path(c.folder).name}"
        if label in policies:
            parser.error(f"--checkpoint: {c.folder} is given twice (or shares its column name {label!r})")
        policies[label] = marl.policy(env) if marl else checkpoint_policy(c, env=env)
        labels.append(label)
    settings = EvalSettings(transient=args.transient)
    seeds = range(args.seed_start, args.seed_start + args.seeds)
    results, traces = compare(env, policies, seeds, settings, progress=True)

    ref = results[baseline]["summary"]["image_error_after_transient"]["mean"]
    ratios = {}
    for label in list(policies)[1:]:
        learned = results[label]["summary"]["image_error_after_transient"]["mean"]
        ratios[label] = learned / ref if ref and math.isfinite(ref) and math.isfinite(learned) else math.nan
    shown_folders = ", ".join(str(c.folder) for _, c in loaded)
    print(f"\n{env.scenario.name} ({env.obs_mode} observations), checkpoint {shown_folders}, {args.seeds} seeds")
    print(format_table(comparison_columns(results, per_follower=args.per_follower)))
    for label, ratio in ratios.items():
        print(f"{label} / {baseline}, image error after transient: {ratio:.2f}")
    # paired by seed and follower, against the reference and (when it runs) the filtered reference
    rivals = [r for r in (baseline, "filtered_reference") if r in results]
    paired = {label: {r: paired_difference(results[label], results[r]) for r in rivals if r != label}
              for label in list(policies)[1:]}
    for label, against in paired.items():
        for rival, d in against.items():
            print(f"{label} - {rival}, image error after transient, paired by seed and follower: "
                  f"{d['mean']:+.2e} +- {d['se']:.1e} (standard error, {d['n']} pairs)")
    config = {"scenario": env.scenario.raw, "scenario_source": env.scenario.source, "obs_mode": env.obs_mode,
              "checkpoint": str(ck.folder), "checkpoint_kind": ck.kind, "checkpoint_config": ck.config,
              "checkpoints": [{"folder": str(c.folder), "kind": c.kind, "label": label, "config": c.config}
                              for (_, c), label in zip(loaded, labels)],
              "also": list(args.also), "seeds": list(seeds), "settings": results[baseline]["settings"],
              **({} if baseline == "reference" else {"baseline": baseline})}
    files = list(save_results(args.out, {"policies": results, "ratio_image_error_after_transient": ratios[labels[0]],
                                         "ratios_image_error_after_transient": ratios,
                                         "paired_differences_image_error_after_transient": paired}, config))
    if not args.no_plots:
        files += plots_or_note(lambda: plot_traces(traces, env, args.out))
    print("\nwrote " + ", ".join(str(f) for f in files))
    env.close()
    return results


def _marl_checkpoint(folder: Path):
    """The MAPPO/IPPO checkpoint in ``folder`` (:mod:`omniform_env.rl.torchrl_marl`), or None for any other kind."""
    from ..rl import torchrl_marl

    return torchrl_marl.load_marl_checkpoint(folder) if torchrl_marl.is_marl_checkpoint(folder) else None


if __name__ == "__main__":
    sys.exit(run(main))
