"""The paper's Figure 2 from pixels: a rendered camera frame, its Lucas-Kanade flow, its segmentation.

    python baselines/figure2_pixels.py --out docs/results/figure2_pixels

Runs the V-formation in the ``image_segmented`` mode with the reference policy up to
``--time`` seconds and writes figure2_pixels.png and results.json into --out
(:func:`omniform_env.evaluation.pixel_figure.figure2_from_pixels`).
"""

import argparse
import sys
from pathlib import Path

from omniform_env.evaluation.pixel_figure import figure2_from_pixels


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/figure2_pixels"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time", type=float, default=20.0, help="[s] the frame shown")
    parser.add_argument("--follower", type=int, default=0)
    args = parser.parse_args(argv)
    result = figure2_from_pixels(args.out, seed=args.seed, time=args.time, follower=args.follower)
    print(f"{result['points']} tracked points, {result['moving']} moving; wrote {args.out / 'figure2_pixels.png'}")
    return result


if __name__ == "__main__":
    main()
    sys.exit(0)
