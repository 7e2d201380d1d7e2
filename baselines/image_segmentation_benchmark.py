"""Segmentation on image-derived flow: the segmentation benchmark's base scene, rendered and tracked.

    python baselines/image_segmentation_benchmark.py --out docs/segmentation_images

The base scene of ``configs/benchmarks/segmentation.yaml`` (m = 5, background + two
robots of radius 0.25, the same velocity distributions), rendered at 512 px and
tracked by Lucas-Kanade (:func:`omniform_env.perception.image_scenes.image_flow_scene`),
segmented by the three methods with the number of motions estimated and given.
Prints misclassification in %, writes results.json into --out.
"""

import argparse
import json
import sys
from pathlib import Path

import yaml

from omniform_env.perception.image_scenes import image_segmentation_trials
from omniform_env.sim.scenario import CONFIG_DIR


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/segmentation_images"))
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--size", type=int, default=512, help="image side [pixels]")
    args = parser.parse_args(argv)
    cfg = yaml.safe_load((CONFIG_DIR / "benchmarks" / "segmentation.yaml").read_text())
    scene = dict(cfg["scene"], size=args.size)
    seeds = range(int(cfg["seed_start"]), int(cfg["seed_start"]) + args.seeds)
    result = {"scene": scene, "seeds": list(seeds), "methods": cfg["methods"],
              "base": image_segmentation_trials(cfg["methods"], scene, seeds),
              "base_known_k": image_segmentation_trials(cfg["methods"], scene, seeds, known_k=True)}
    lines = ["| case | points (on robots) | " + " | ".join(cfg["methods"]) + " |", "|" + "---|" * (2 + len(cfg["methods"]))]
    for key, name in (("base", "base, k estimated"), ("base_known_k", "base, k given")):
        r = result[key]
        lines.append(f"| {name} | {r['points']:.0f} ({r['robot_points']:.0f}) | "
                     + " | ".join(f"{100 * r[m]['error']:.1f}" for m in cfg["methods"]) + " |")
    table = "\n".join(lines)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(result, indent=2))
    (args.out / "table.md").write_text(table + "\n")
    return result


if __name__ == "__main__":
    main()
    sys.exit(0)
