"""eq. (13) on segmented observations with its gains scaled: does a lower gain filter the pixel-estimate noise?"""
import sys, time
from omniform_env import FormationEnv
from omniform_env.evaluation.harness import EvalSettings, evaluate
from omniform_env.policies.reference import FeedbackLinearizationPolicy
env = FormationEnv("random_leader", obs_mode="segmented")
seeds = range(100, 100 + int(sys.argv[1]))
for s in map(float, sys.argv[2:]):
    pol = FeedbackLinearizationPolicy(env, k1=2.5 * s, k2=1.76 * s)
    t = time.perf_counter()
    r, _ = evaluate(env, pol, seeds, EvalSettings(transient=10.0))
    m = r["summary"]
    print(f"gain x{s}: {m['image_error_after_transient']['mean']:.3e} success {m['success_rate']:.2f} "
          f"({time.perf_counter() - t:.0f}s)", flush=True)
