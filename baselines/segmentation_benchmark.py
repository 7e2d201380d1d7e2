"""Benchmark the three motion-segmentation methods on synthetic multibody flow scenes.

    python baselines/segmentation_benchmark.py --out results/segmentation

Misclassification (up to label permutation) of "paper", "shape_interaction" and
"ego_consensus" against flow noise, number of frames m, number of motions and the
robots' size, with the number of motions estimated (and, at the base scene, also
given), plus time per call. Prints a table; writes results.json (with the resolved
config), config.yaml, misclassification.png and figure2.png (one frame's points
with their flows, coloured by segment) into --out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml

from omniform_env.cli import add_override_argument, parse_overrides
from omniform_env.perception import segment_motions
from omniform_env.perception.synthetic import resolve_benchmark_config, segmentation_benchmark, synthetic_flow_scene
from omniform_env.sim.scenario import CONFIG_DIR

DEFAULT_CONFIG = CONFIG_DIR / "benchmarks" / "segmentation.yaml"


def format_table(result: dict) -> str:
    """Markdown table: one row per (factor, value), misclassification % per method."""
    methods = result["config"]["methods"]
    head = "| factor | value | apparent radius | " + " | ".join(methods) + " |"
    lines = [head, "|" + "---|" * (3 + len(methods))]

    def row(factor, value, trials):
        cells = " | ".join(f"{100 * trials[m]['error']:.1f}" for m in methods)
        return f"| {factor} | {value} | {trials['apparent_radius']:.3f} | {cells} |"

    lines.append(row("base, k estimated", "-", result["base"]))
    lines.append(row("base, k given", "-", result["base_known_k"]))
    for name, entries in result["sweeps"].items():
        lines.extend(row(name, e["value"], e) for e in entries)
    lines.append("| k estimated right (base) | | | "
                 + " | ".join(f"{100 * result['base'][m]['k_correct']:.0f}%" for m in methods) + " |")
    lines.append("| median time per call [ms] (base) | | | "
                 + " | ".join(f"{result['base'][m]['time_ms']:.1f}" for m in methods) + " |")
    return "\n".join(lines)


def plot_sweeps(result: dict, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweeps = result["sweeps"]
    fig, axes = plt.subplots(1, max(len(sweeps), 1), figsize=(4 * max(len(sweeps), 1), 3.4), squeeze=False)
    for ax, (name, entries) in zip(axes[0], sweeps.items()):
        xs = [e["value"] for e in entries]
        for m in result["config"]["methods"]:
            ax.plot(xs, [100 * e[m]["error"] for e in entries], "o-", label=m)
        ax.set_xlabel(name)
        ax.set_ylabel("misclassified [%]")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_figure2(config: dict, path: Path, seed: int = 0) -> Path:
    """Figure 2 of the paper, synthetic: frame 1's flows, ground truth and each method's segments."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sc = synthetic_flow_scene(seed, **config["scene"])
    panels = [("ground truth", sc.labels)] + [
        (m, segment_motions(sc.W, method=m, pixels=sc.pixels, z_ground=sc.z_ground, rng=seed))
        for m in config["methods"]]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.8))
    colours = plt.get_cmap("tab10")
    f = sc.flows[:, 0]
    for ax, (title, lab) in zip(np.atleast_1d(axes), panels):
        ax.add_patch(plt.Circle((0, 0), 1.0, fill=False, ls=":", color="0.5"))
        ax.quiver(sc.pixels[:, 0], sc.pixels[:, 1], f[:, 0], f[:, 1], color=colours(lab % 10),
                  angles="xy", scale_units="xy", scale=2.0, width=0.004)
        ax.set_title(f"{title} ({lab.max() + 1} groups)", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="benchmark YAML")
    parser.add_argument("--seeds", type=int, default=None, help="scenes per cell (overrides the config)")
    parser.add_argument("--out", type=Path, default=Path("results/segmentation"), help="output folder")
    parser.add_argument("--no-plots", action="store_true")
    add_override_argument(parser)
    args = parser.parse_args(argv)
    with open(args.config) as fh:
        overrides = yaml.safe_load(fh) or {}
    for key, value in parse_overrides(args.overrides).items():
        overrides[key] = dict(overrides.get(key, {}), **value) if isinstance(value, dict) else value
    if args.seeds is not None:
        overrides["seeds"] = args.seeds
    config = resolve_benchmark_config(overrides)
    result = segmentation_benchmark(config)
    print(format_table(result))
    args.out.mkdir(parents=True, exist_ok=True)
    files = [args.out / "results.json", args.out / "config.yaml"]
    files[0].write_text(json.dumps(result, indent=2))
    files[1].write_text(yaml.safe_dump(config, sort_keys=False))
    if not args.no_plots:
        files += [plot_sweeps(result, args.out / "misclassification.png"),
                  plot_figure2(config, args.out / "figure2.png")]
    print("\nwrote " + ", ".join(str(f) for f in files))
    return result


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
