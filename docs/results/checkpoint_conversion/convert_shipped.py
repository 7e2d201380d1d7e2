"""Convert the shipped policies to the safe checkpoint format and check they act exactly as before.

    OMNIFORM_ENV_THREADS=1 python docs/results/checkpoint_conversion/convert_shipped.py

For each folder of baselines/pretrained that still holds model.zip: evaluate the pickle
checkpoint (trust_pickle) on fixed seeds, convert it into a temporary folder, evaluate the
converted one on the same seeds, require identical results (every metric of every episode)
and identical actions on the recorded observations, then convert in place (the pickle files
go). Writes results.json beside this script.
"""

import json
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

from omniform_env.evaluation import evaluate
from omniform_env.evaluation.reports import jsonable
from omniform_env.rl.checkpoints import (PickleCheckpointWarning, checkpoint_env, checkpoint_policy,
                                         convert_checkpoint, load_checkpoint)

torch.set_num_threads(1)
warnings.simplefilter("ignore", PickleCheckpointWarning)
ROOT = Path(__file__).resolve().parents[3]
OUT = Path(__file__).resolve().parent / "results.json"
SEEDS = {"oracle": [0, 1, 2], "features": [0, 1], "segmented": [0, 1]}


def run(ck, seeds):
    env = checkpoint_env(ck.config)
    results, traces = evaluate(env, checkpoint_policy(ck, env=env), seeds)
    obs = env.batch.reset(seed=seeds[0])[0]
    actions = checkpoint_policy(ck, env=env).act(obs)
    env.close()
    return json.loads(json.dumps(jsonable(results))), actions


report = json.loads(OUT.read_text()) if OUT.is_file() else {}
for folder in sorted((ROOT / "baselines" / "pretrained").iterdir()):
    if not (folder / "model.zip").is_file():
        continue
    old = load_checkpoint(folder, trust_pickle=True)
    mode = old.config.get("obs_mode") or "oracle"
    seeds = SEEDS.get(mode, SEEDS["segmented"])
    before, a_before = run(old, seeds)
    with tempfile.TemporaryDirectory() as tmp:
        converted = convert_checkpoint(folder, Path(tmp) / folder.name, trust_pickle=True)
        after, a_after = run(load_checkpoint(converted), seeds)
    same = before == after and np.array_equal(a_before, a_after)
    print(f"{folder.name}: {mode}, seeds {seeds}: identical {same}", flush=True)
    if not same:
        sys.exit(f"{folder.name}: the converted checkpoint does not act as the pickle one")
    size_before = sum(p.stat().st_size for p in folder.iterdir())
    convert_checkpoint(folder, trust_pickle=True)
    for name in ("model.zip", "vecnormalize.pkl"):
        assert not (folder / name).exists()
    report[folder.name] = {"obs_mode": mode, "seeds": seeds, "identical": same,
                           "bytes_before": size_before, "bytes_after": sum(p.stat().st_size for p in folder.iterdir()),
                           "summary_before": before["summary"], "summary_after": after["summary"]}
    OUT.write_text(json.dumps(report, indent=2) + "\n")
