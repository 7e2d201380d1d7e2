"""Segmentation on image-derived flow: the segmentation benchmark's base scene, rendered and tracked.

    python baselines/image_segmentation_benchmark.py --out docs/results/segmentation_images

The base scene of ``configs/benchmarks/segmentation.yaml`` (m = 5, background + two
robots of radius 0.25, the same velocity distributions), rendered at 1024 px (the
robots' footprints textured) and tracked by Lucas-Kanade
(:func:`omniform_env.perception.image_scenes.image_flow_scene`), segmented by the three
methods with the number of motions estimated and given, and with the flow noise
estimated by each method per scene or handed to them as the tracker's noise measured
on robot-free scenes (:func:`~omniform_env.perception.image_scenes.calibrate_flow_noise`,
seeds 1000 on). Prints misclassification in %, writes results.json and table.md into --out.
"""

import argparse
import json
import sys
from pathlib import Path

import yaml

from omniform_env.perception.image_scenes import (
    SCENE_IMAGE_SIZE,
    calibrate_flow_noise,
    image_flow_scene,
    image_segmentation_trials,
)
from omniform_env.sim.scenario import CONFIG_DIR

CALIBRATION_SEED = 1000
"""Robot-free calibration scenes use seeds from here on (the scored scenes use the config's seeds)."""


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/segmentation_images"))
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--calibration-seeds", type=int, default=5, help="robot-free scenes for the noise level")
    parser.add_argument("--size", type=int, default=SCENE_IMAGE_SIZE, help="image side [pixels]")
    args = parser.parse_args(argv)
    cfg = yaml.safe_load((CONFIG_DIR / "benchmarks" / "segmentation.yaml").read_text())
    scene = dict(cfg["scene"], size=args.size)
    seeds = list(range(int(cfg["seed_start"]), int(cfg["seed_start"]) + args.seeds))
    kw = {k: v for k, v in scene.items() if k != "flow_noise"}
    scenes = [image_flow_scene(seed, **kw) for seed in seeds]
    noise = calibrate_flow_noise(scene, range(CALIBRATION_SEED, CALIBRATION_SEED + args.calibration_seeds))
    methods = cfg["methods"]
    cases = (("base", "noise estimated, k estimated", False, None),
             ("base_known_k", "noise estimated, k given", True, None),
             ("calibrated", "noise calibrated, k estimated", False, noise),
             ("calibrated_known_k", "noise calibrated, k given", True, noise))
    result = {"scene": scene, "seeds": seeds, "methods": methods, "calibrated_noise_std": noise,
              "calibration_seeds": list(range(CALIBRATION_SEED, CALIBRATION_SEED + args.calibration_seeds))}
    lines = ["| case | points (on robots) | " + " | ".join(methods) + " |", "|" + "---|" * (2 + len(methods))]
    for key, name, known_k, noise_std in cases:
        r = result[key] = image_segmentation_trials(methods, scene, seeds, known_k=known_k, noise_std=noise_std,
                                                    scenes=scenes)
        lines.append(f"| {name} | {r['points']:.0f} ({r['robot_points']:.0f}) | "
                     + " | ".join(f"{100 * r[m]['error']:.1f}" for m in methods) + " |")
    table = "\n".join(lines) + f"\n\ncalibrated flow noise: {noise:.5f} image units / s per component\n"
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(result, indent=2))
    (args.out / "table.md").write_text(table)
    return result


if __name__ == "__main__":
    main()
    sys.exit(0)
