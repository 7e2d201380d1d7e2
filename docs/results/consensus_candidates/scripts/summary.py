"""Per candidate: mean +- std (ddof 1) over seeds of the per-seed mean image error after the transient,
successes, and the per-seed paired difference to the default."""
import json

import numpy as np


def per_seed(name):
    d = json.load(open(f"runs/{name}/results.json"))
    eps = d["episodes"]
    e = np.array([np.mean(x["image_error_after_transient"]) for x in eps])
    s = sum(all(x["success"]) for x in eps)
    return np.array([x["seed"] for x in eps]), e, s


for suffix, base in (("vf", "base_vf"), ("rl", "base_rl"), ("vf20", "base_vf20")):
    bs, be, _ = per_seed(base)
    for cand in ["base", "s128", "s64", "r2", "r1", "s128r2", "s64r2", "s128r1", "s64r1", "s32r1"]:
        name = base if cand == "base" else f"{cand}_{suffix}"
        try:
            seeds, e, s = per_seed(name)
        except FileNotFoundError:
            continue
        assert (seeds == bs).all()
        d = e - be
        print(f"{suffix:5s} {cand:8s} {e.mean()*1e3:.3f}e-03 +- {e.std(ddof=1)*1e3:.3f}e-03  success {s}/{len(e)}  "
              f"paired diff {d.mean()*1e3:+.3f}e-03 +- {d.std(ddof=1)*1e3:.3f}e-03 "
              f"(max |d| {np.abs(d).max()*1e3:.3f}e-03)")
