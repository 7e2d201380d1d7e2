"""Which measured field sets the segmented floor? eq. (13) on segmented observations with some fields made exact."""
import sys, time
from omniform_env import FormationEnv
from omniform_env.env.layouts import SUMMARY_FIELDS as F
from omniform_env.env.modes import OracleObservation
from omniform_env.evaluation.harness import EvalSettings, evaluate
from omniform_env.policies.reference import FeedbackLinearizationPolicy

env = FormationEnv("random_leader", obs_mode="segmented")
ref = FeedbackLinearizationPolicy(env)
oracle = OracleObservation(env.batch.world)
seeds = range(100, 100 + int(sys.argv[1]))
variants = {"segmented": [], "exact flow + own motion": ["flow", "own_motion"], "exact pixel": ["pixel", "error"],
            "exact pixel + G d": ["pixel", "error", "leader_term"]}

class Hybrid:
    def __init__(self, fields): self.fields = fields
    def __call__(self, observations):
        exact = oracle.observe()[0]
        out = {}
        for a, o in observations.items():
            o = o.copy(); i = env.possible_agents.index(a)
            for f in self.fields:
                o[F[f]] = exact[i, F[f]]
            out[a] = ref.act(o[None])[0]
        return out
for name in sys.argv[2:]:
    t = time.perf_counter()
    r, _ = evaluate(env, Hybrid(variants[name]), seeds, EvalSettings(transient=10.0))
    s = r["summary"]
    print(f"{name:20s} {s['image_error_after_transient']['mean']:.3e} success {s['success_rate']:.2f} "
          f"({time.perf_counter() - t:.0f}s)", flush=True)
