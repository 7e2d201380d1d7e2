"""The motion-segmentation benchmark on synthetic multibody flow scenes (results only).

    python -m omniform_env segmentation --out results/segmentation
    python -m omniform_env segmentation --seeds 3 --set sweeps={} --out /tmp/seg   # the base scene only

Runs :func:`omniform_env.perception.synthetic.segmentation_benchmark` with the shipped
config (``configs/benchmarks/segmentation.yaml``, installed with the package) or
``--config``, ``--seeds`` and ``--set`` overrides; prints each method's
misclassification at the base scene and on every sweep and writes results.json and
config.yaml into --out. The plots (misclassification.png, figure2.png) are drawn by
``baselines/segmentation_benchmark.py``, which runs the same library function.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml

from ..perception.synthetic import resolve_benchmark_config, segmentation_benchmark
from ..sim.scenario import CONFIG_DIR, read_yaml
from . import add_override_argument, command_parser, parse_overrides, positive_int, run

__all__ = ["DEFAULT_CONFIG", "main", "summary_lines"]

DEFAULT_CONFIG = CONFIG_DIR / "benchmarks" / "segmentation.yaml"


def summary_lines(result: dict) -> list[str]:
    """One line per (factor, value): misclassification [%] of each method."""
    methods = result["config"]["methods"]
    lines = ["factor = value: " + ", ".join(methods) + " [% misclassified]"]

    def row(label: str, trials: dict) -> str:
        return f"{label}: " + ", ".join(f"{100 * trials[m]['error']:.1f}" for m in methods)

    lines.append(row("base, k estimated", result["base"]))
    lines.append(row("base, k given", result["base_known_k"]))
    for name, entries in result["sweeps"].items():
        lines.extend(row(f"{name} = {e['value']}", e) for e in entries)
    return lines


def main(argv: list[str] | None = None) -> dict:
    parser = command_parser("segmentation", __doc__)
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="benchmark YAML")
    parser.add_argument("--seeds", type=positive_int, default=None, help="scenes per cell (overrides the config)")
    parser.add_argument("--out", type=Path, default=Path("results/segmentation"), help="output folder")
    add_override_argument(parser)
    args = parser.parse_args(argv)
    overrides = read_yaml(args.config, ValueError) or {}
    if not isinstance(overrides, dict):
        raise ValueError(f"{args.config}: a benchmark config must be a mapping of keys")
    for key, value in parse_overrides(args.overrides).items():
        overrides[key] = dict(overrides.get(key) or {}, **value) if isinstance(value, dict) and value else value
    if args.seeds is not None:
        overrides["seeds"] = args.seeds
    config = resolve_benchmark_config(overrides)
    result = segmentation_benchmark(config)
    print("\n".join(summary_lines(result)))
    args.out.mkdir(parents=True, exist_ok=True)
    files = [args.out / "results.json", args.out / "config.yaml"]
    files[0].write_text(json.dumps(result, indent=2))
    files[1].write_text(yaml.safe_dump(config, sort_keys=False))
    print("\nwrote " + ", ".join(str(f) for f in files))
    return result


if __name__ == "__main__":
    sys.exit(run(main))
