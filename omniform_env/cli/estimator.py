"""Train the learned estimator of the followed robot on ``features`` observations, then measure it.

    python -m omniform_env estimator --recipe random_leader_features \
        --out baselines/pretrained/estimator_random_leader_features
    python -m omniform_env estimator --recipe random_leader_features --set training.rollouts=2 --out /tmp/est

A recipe is a block of ``configs/estimator.yaml`` (``training``: :data:`~omniform_env.rl.estimator.
ESTIMATOR_TRAINING_DEFAULTS`, ``network``: :data:`~omniform_env.rl.estimator.ESTIMATOR_DEFAULTS`,
``evaluation``: seeds); ``--set`` overrides any key, dotted. Trains with
:func:`~omniform_env.rl.estimator.train_estimator` (the simulator's labels supervise it; it reads only
the observation), then measures its pixel error beside the perception pipeline's on the evaluation
seeds (:func:`~omniform_env.rl.estimator.evaluate_estimator`), prints both and writes
estimator.pt, estimator.json (settings, training curve, the evaluation) and config.yaml into --out.
A policy reads it through ``memory: {kind: estimator, path: OUT}`` (``configs/ppo.yaml``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import yaml

from ..sim.scenario import CONFIG_DIR, merge_overrides, read_yaml
from . import add_override_argument, command_parser, parse_overrides, prepare_out, run

__all__ = ["ESTIMATOR_CONFIG", "load_estimator_recipe", "main"]

ESTIMATOR_CONFIG = CONFIG_DIR / "estimator.yaml"
_BLOCKS = ("training", "network", "evaluation")
_EVALUATION_DEFAULTS = {"seed_start": 1000, "seeds": 10, "transient": 10.0}


def load_estimator_recipe(name: str, path: Path = ESTIMATOR_CONFIG, overrides: dict | None = None) -> dict:
    """The recipe ``name`` of ``path`` with ``overrides``; an unknown recipe or key is a ``ValueError`` naming it."""
    data = read_yaml(path, ValueError) or {}
    if not isinstance(data, dict) or name not in data:
        names = ", ".join(data) if isinstance(data, dict) else "none"
        raise ValueError(f"unknown estimator recipe {name!r} in {path} (recipes: {names})")
    cfg = merge_overrides(data[name] or {}, overrides or {})
    unknown = sorted(set(cfg) - set(_BLOCKS))
    if unknown:
        raise ValueError(f"unknown key {unknown[0]!r} in estimator recipe {name!r} (allowed: {', '.join(_BLOCKS)})")
    ev = dict(_EVALUATION_DEFAULTS, **(cfg.get("evaluation") or {}))
    bad = sorted(set(ev) - set(_EVALUATION_DEFAULTS))
    if bad:
        raise ValueError(f"unknown key evaluation.{bad[0]} (allowed: {', '.join(_EVALUATION_DEFAULTS)})")
    return {"training": dict(cfg.get("training") or {}), "network": dict(cfg.get("network") or {}), "evaluation": ev}


def main(argv: list[str] | None = None) -> dict:
    from ..rl.estimator import evaluate_estimator, save_estimator, train_estimator

    parser = command_parser("estimator", __doc__)
    parser.add_argument("--recipe", default="random_leader_features", help="a block of --config")
    parser.add_argument("--config", type=Path, default=ESTIMATOR_CONFIG, help="estimator recipes (YAML)")
    parser.add_argument("--out", type=Path, required=True, help="the estimator's folder")
    parser.add_argument("--overwrite", action="store_true", help="replace an estimator already in --out")
    add_override_argument(parser)
    args = parser.parse_args(argv)
    cfg = load_estimator_recipe(args.recipe, args.config, parse_overrides(args.overrides))
    prepare_out(args.out, args.overwrite, produces=("estimator.pt", "estimator.json"))
    start = time.perf_counter()
    estimator, record = train_estimator(cfg["training"], cfg["network"], out=args.out)
    ev = cfg["evaluation"]
    seeds = range(int(ev["seed_start"]), int(ev["seed_start"]) + int(ev["seeds"]))
    report = evaluate_estimator(estimator, record["settings"]["scenario"], seeds, float(ev["transient"]))
    wall = time.perf_counter() - start
    print(f"pixel error after {ev['transient']} s, seeds {seeds.start}-{seeds.stop - 1} (image units):")
    for name, r in report.items():
        print(f"  {name:<10} mean {r['pixel_error_mean']:.2e}  median {r['pixel_error_median']:.2e}  "
              f"p95 {r['pixel_error_p95']:.2e}  not measured in view {r['not_measured_in_view']} "
              f"of {r['camera_steps']} camera-steps")
    settings = record.pop("settings")
    save_estimator(estimator, args.out, training=settings,
                   report={"training": record, "evaluation": report, "wall_seconds": wall, "recipe": args.recipe})
    (Path(args.out) / "config.yaml").write_text(yaml.safe_dump({"recipe": args.recipe, **cfg}, sort_keys=False))
    print(f"wrote {args.out}/estimator.pt, estimator.json, config.yaml ({wall:.0f} s)")
    return report


if __name__ == "__main__":
    sys.exit(run(main))
