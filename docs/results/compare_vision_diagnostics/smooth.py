"""Is the segmented floor reducible by filtering? eq. (13) low-passed with the last command in the observation."""
import sys, time
import numpy as np
from omniform_env import FormationEnv
from omniform_env.env.layouts import SUMMARY_FIELDS
from omniform_env.evaluation.harness import EvalSettings, evaluate
from omniform_env.policies.reference import FeedbackLinearizationPolicy

env = FormationEnv("random_leader", obs_mode="segmented")
ref = FeedbackLinearizationPolicy(env)
seeds = range(100, 100 + int(sys.argv[1]))

class Smoothed:
    def __init__(self, beta): self.beta = beta
    def __call__(self, observations):
        out = {}
        for a, o in observations.items():
            u = ref.act(o[None])[0].astype(np.float64)
            last = o[SUMMARY_FIELDS["last_command"]] / ref.action_scale
            out[a] = (self.beta * u + (1 - self.beta) * last).astype(np.float32)
        return out
res = {}
for beta in map(float, sys.argv[2:]):
    t = time.perf_counter()
    r, _ = evaluate(env, Smoothed(beta), seeds, EvalSettings(transient=10.0))
    s = r["summary"]
    res[beta] = (s["image_error_after_transient"]["mean"], s["success_rate"], sum(s["terminations"].values()))
    print(beta, res[beta], f"{time.perf_counter() - t:.0f}s", flush=True)
