"""Convert stable-baselines3 pickle checkpoints to the safe format, checking each acts exactly as before.

    python baselines/convert_checkpoints.py --trust-pickle                       # the shipped policies
    python baselines/convert_checkpoints.py --trust-pickle --root runs --out runs/conversion.json

For each folder under ``--root`` (default ``baselines/pretrained``) that still holds ``model.zip``:
evaluate the pickle checkpoint on fixed seeds (0-2 for oracle observations, 0-1 for the vision
modes), convert it into a temporary folder, evaluate the converted one on the same seeds, require
identical results (every metric of every episode) and identical actions on the first observation,
then convert it in place (the pickle files go). The report (sizes, seeds, summaries before and
after) goes to ``--out`` (default ``docs/results/checkpoint_conversion/results.json``). Loading a
pickle runs whatever code it holds, hence ``--trust-pickle``: only for folders you trust.
"""

import argparse
import json
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from omniform_env.evaluation import evaluate
from omniform_env.evaluation.reports import jsonable
from omniform_env.rl.checkpoints import (
    PickleCheckpointWarning,
    checkpoint_env,
    checkpoint_policy,
    convert_checkpoint,
    load_checkpoint,
)

SEEDS = {"oracle": [0, 1, 2], "features": [0, 1], "segmented": [0, 1]}


def _run(ck, seeds):
    env = checkpoint_env(ck.config)
    results, _ = evaluate(env, checkpoint_policy(ck, env=env), seeds)
    obs = env.batch.reset(seed=seeds[0])[0]
    actions = checkpoint_policy(ck, env=env).act(obs)
    env.close()
    return json.loads(json.dumps(jsonable(results))), actions


def convert_folder(folder: Path, seeds=None) -> dict:
    """Convert one pickle folder in place after checking the converted copy acts identically; its report."""
    old = load_checkpoint(folder, trust_pickle=True)
    mode = old.config.get("obs_mode") or "oracle"
    seeds = list(seeds) if seeds is not None else SEEDS.get(mode, SEEDS["segmented"])
    before, a_before = _run(old, seeds)
    with tempfile.TemporaryDirectory() as tmp:
        converted = convert_checkpoint(folder, Path(tmp) / folder.name, trust_pickle=True)
        after, a_after = _run(load_checkpoint(converted), seeds)
    if before != after or not np.array_equal(a_before, a_after):
        raise SystemExit(f"{folder}: the converted checkpoint does not act as the pickle one; nothing changed")
    size_before = sum(p.stat().st_size for p in folder.iterdir())
    convert_checkpoint(folder, trust_pickle=True)
    return {"obs_mode": mode, "seeds": seeds, "identical": True, "bytes_before": size_before,
            "bytes_after": sum(p.stat().st_size for p in folder.iterdir()),
            "summary_before": before["summary"], "summary_after": after["summary"]}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("baselines/pretrained"))
    parser.add_argument("--out", type=Path, default=Path("docs/results/checkpoint_conversion/results.json"))
    parser.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 for every folder (default: by mode)")
    parser.add_argument("--trust-pickle", action="store_true", help="required: loading a pickle runs its code")
    args = parser.parse_args(argv)
    if not args.trust_pickle:
        parser.error("--trust-pickle is required: loading a pickle checkpoint runs whatever code it holds")
    if not args.root.is_dir():
        parser.error(f"--root: no folder {str(args.root)!r}")
    warnings.simplefilter("ignore", PickleCheckpointWarning)
    report = json.loads(args.out.read_text()) if args.out.is_file() else {}
    for folder in sorted(p for p in args.root.iterdir() if (p / "model.zip").is_file()):
        report[folder.name] = convert_folder(folder, None if args.seeds is None else range(args.seeds))
        print(f"{folder.name}: {report[folder.name]['obs_mode']}, identical; "
              f"{report[folder.name]['bytes_before']:,} -> {report[folder.name]['bytes_after']:,} bytes", flush=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    return report


if __name__ == "__main__":
    main()
    sys.exit(0)
