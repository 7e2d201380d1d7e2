"""Cost of the compiled pipeline per camera-step for consensus candidates, alternated with the default.

Records every ``seed_rows``/``update`` call of the single ``random_leader`` segmented env's pipeline over ten
100-step episodes of the reference policy (seeds 0-9), then replays them on fresh compiled pipelines built
under each candidate's constants, alternating the candidates, and reports the median and min CPU time per
camera-step over the repeats.
"""
import sys
import time

import numpy as np

from omniform_env import FeedbackLinearizationPolicy, make
from omniform_env.perception import estimators, tracker
from omniform_env.perception.tracker import VisionPipeline
from omniform_env.vision import SensorConfig

CANDS = [("default", None, 3), ("S=128", 128, 3), ("S=64", 64, 3), ("R=2", None, 2), ("R=1", None, 1),
         ("S=128,R=2", 128, 2), ("S=64,R=2", 64, 2), ("S=128,R=1", 128, 1), ("S=64,R=1", 64, 1), ("S=32,R=1", 32, 1)]
if len(sys.argv) > 2:
    CANDS = [c for c in CANDS if c[0] in sys.argv[2].split(";")]
REPEATS = int(sys.argv[1]) if len(sys.argv) > 1 else 30

env = make("random_leader", obs_mode="segmented")
pipe = env.batch.obs_model.pipeline
calls = []
upd, seed = pipe.update, pipe.seed_rows
pipe.update = lambda *a, rows=None: (calls.append(("u", tuple(np.array(x) for x in a), rows)), upd(*a, rows=rows))[1]
pipe.seed_rows = lambda rows, keys: (calls.append(("s", (np.array(rows), np.array(keys)), None)), seed(rows, keys))[1]
for s in range(10):
    obs, _ = env.reset(seed=s)
    policy = FeedbackLinearizationPolicy(env)
    for _ in range(100):
        obs, *_ = env.step(policy(obs))
sc = env.scenario
cameras = pipe.batch
n_cam_steps = sum(a[0].shape[0] for k, a, r in calls if k == "u")
print(f"{len(calls)} calls, {n_cam_steps} camera-steps, {cameras} cameras; counts {pipe.counts}")


def build(sp, nr):
    tracker.SCORE_POINTS, estimators.N_REFITS = sp, nr
    p = VisionPipeline(sc.z_ground, sc.dt, SensorConfig.from_dict(sc.sensor), batch=cameras, compiled=True)
    tracker.SCORE_POINTS, estimators.N_REFITS = None, 3
    return p


kern = pipe.backend.kernels("omniform_env.perception.compiled")
_kernel = kern.pipeline_update
_ktimes = []


def _timed(*a):
    t0 = time.perf_counter_ns()
    _kernel(*a)
    _ktimes.append(time.perf_counter_ns() - t0)


kern.pipeline_update = _timed


def replay(p):
    """(CPU time of the whole replay, wall time of each pipeline_update call) [s]."""
    _ktimes.clear()
    t0 = time.process_time()
    for kind, args, rows in calls:
        if kind == "s":
            p.seed_rows(*args)
        else:
            p.update(*args, rows=rows)
    return time.process_time() - t0, np.array(_ktimes) * 1e-9


for _, sp, nr in CANDS:                                         # compile and warm up
    replay(build(sp, nr))
times = {name: [] for name, _, _ in CANDS}
ktimes = {name: [] for name, _, _ in CANDS}
counts = {}
for r in range(REPEATS):
    order = CANDS if r % 2 == 0 else CANDS[::-1]
    for name, sp, nr in order:
        p = build(sp, nr)
        total, per_call = replay(p)
        times[name].append(total / n_cam_steps * 1e6)
        ktimes[name].append(per_call)
        counts[name] = dict(p.counts)
us = 1e6 / n_cam_steps
rows = {}
for name, _, _ in CANDS:
    k = np.array(ktimes[name])                                   # (repeats, calls)
    rows[name] = (np.median(k.sum(1)) * us, k.min(0).sum() * us, np.median(times[name]))
b = rows["default"]
print(f"per camera-step, {REPEATS} repeats alternated; kernel = compiled.pipeline_update only, "
      f"update = VisionPipeline.update (CPU time)")
print(f"{'candidate':12s} {'kernel med':>10s} {'ratio':>6s} {'kernel sum-of-min':>17s} {'ratio':>6s} "
      f"{'update med':>10s} {'ratio':>6s}")
for name, (a, c, d) in rows.items():
    print(f"{name:12s} {a:10.2f} {a / b[0]:6.3f} {c:17.2f} {c / b[1]:6.3f} {d:10.2f} {d / b[2]:6.3f}")
print("paired median ratio (kernel):", {name: round(float(np.median(np.array(ktimes[name]).sum(1)
                                        / np.array(ktimes["default"]).sum(1))), 3) for name, _, _ in CANDS})
print("consensus paths per candidate:", counts)
