"""Which measured field sets the reference policy's floor on vision observations.

    python baselines/vision_diagnostics.py pixel-error --out docs/results/compare_vision_diagnostics
    python baselines/vision_diagnostics.py exact-fields --seeds 5 --fields none flow+own_motion pixel
    python baselines/vision_diagnostics.py gains --seeds 10 --values 1.0 0.5 0.3
    python baselines/vision_diagnostics.py low-pass --seeds 5 --values 1.0 0.5 0.25

Each runs eq. (13) on ``random_leader`` ``segmented`` observations (``--scenario``, ``--obs-mode``)
from seed 100 (``--seed-start``) and changes one thing (:mod:`omniform_env.evaluation.diagnostics`);
it prints what it measured and, with ``--out``, writes it as ``<diagnostic>.json`` there.
"""

import argparse
import json
import sys
from pathlib import Path

from omniform_env.evaluation import diagnostics


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("diagnostic", choices=["pixel-error", "exact-fields", "gains", "low-pass"])
    parser.add_argument("--scenario", default="random_leader")
    parser.add_argument("--obs-mode", default="segmented")
    parser.add_argument("--seeds", type=int, default=5, help="number of seeds (pixel-error: of worlds)")
    parser.add_argument("--seed-start", type=int, default=100)
    parser.add_argument("--steps", type=int, default=400, help="pixel-error: steps per world")
    parser.add_argument("--fields", nargs="+", default=list(diagnostics.EXACT_FIELD_SETS),
                        help=f"exact-fields: the sets to run ({', '.join(diagnostics.EXACT_FIELD_SETS)})")
    parser.add_argument("--values", nargs="+", type=float, default=[1.0, 0.5],
                        help="gains: the gain scales; low-pass: the weights beta on the new command")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    seeds = range(args.seed_start, args.seed_start + args.seeds)
    common = {"scenario": args.scenario, "obs_mode": args.obs_mode}
    if args.diagnostic == "pixel-error":
        result = diagnostics.pixel_error_statistics(num_worlds=args.seeds, seed=args.seed_start, steps=args.steps,
                                                    skip=min(100, args.steps // 4), **common)
    elif args.diagnostic == "exact-fields":
        result = diagnostics.with_exact_fields(args.fields, seeds, **common)
    elif args.diagnostic == "gains":
        result = diagnostics.with_scaled_gains(args.values, seeds, **common)
    else:
        result = diagnostics.low_passed(args.values, seeds, **common)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        settings = {"diagnostic": args.diagnostic, "seeds": list(seeds), **common}
        saved = {"settings": settings, "result": result}
        (args.out / f"{args.diagnostic}.json").write_text(json.dumps(saved, indent=2))
    return result


if __name__ == "__main__":
    main()
    sys.exit(0)
