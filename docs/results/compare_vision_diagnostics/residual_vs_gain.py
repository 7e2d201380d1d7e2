"""What the low-noise residual policy learned: its correction against the one that halves eq. (13)'s gains.

Along runs of the residual policy on segmented observations (8 worlds seeded 100, t >= 10 s):
r = residual_scale * PPO's action, d = eq. (13) at half gains - eq. (13), both normalised actions.
"""
import numpy as np
from omniform_env.env.batch import TaskSpec
from omniform_env.policies.reference import FeedbackLinearizationPolicy
from omniform_env.rl.checkpoints import load_checkpoint, SB3Policy

ck = load_checkpoint("baselines/pretrained/ppo_residual_lownoise_random_leader_segmented")
b = TaskSpec.of("random_leader", "segmented").batch(8)
ref, half = FeedbackLinearizationPolicy(b), FeedbackLinearizationPolicy(b, k1=1.25, k2=0.88)
ppo = SB3Policy(ck.model, ck.normalizer)
o = b.reset(seed=100); R, D = [], []
for t in range(400):
    a_ref = ref.act(o); r = ck.config["residual_scale"] * ppo.act(o)
    if t >= 100:
        R.append(r); D.append(half.act(o) - a_ref)
    o, *_ = b.step(a_ref + r)
R, D = np.array(R).reshape(-1, 2), np.array(D).reshape(-1, 2)
for i, name in enumerate(("v", "omega")):
    c = np.corrcoef(R[:, i], D[:, i])[0, 1]
    slope = (R[:, i] * D[:, i]).sum() / (D[:, i] ** 2).sum()
    print(f"{name}: |r| mean {np.abs(R[:, i]).mean():.2e}, |d| mean {np.abs(D[:, i]).mean():.2e}, "
          f"corr(r, d) {c:+.2f}, slope of r on d {slope:+.2f}, mean r {R[:, i].mean():+.2e}")
per = np.array(R).reshape(-1, 8, 2, 2)
for f in range(2):
    print(f"follower {f}: mean r (v, omega) {per[:, :, f].reshape(-1, 2).mean(0)}, std {per[:, :, f].reshape(-1, 2).std(0)}")
