"""Segmented pixel estimate vs the true pixel of the followed robot, along reference runs: bias and spread."""
import numpy as np
from omniform_env.env.batch import TaskSpec
from omniform_env.env.layouts import SUMMARY_FIELDS as F
from omniform_env.env.modes import OracleObservation
from omniform_env.policies.reference import FeedbackLinearizationPolicy
b = TaskSpec.of("random_leader", "segmented").batch(8)
ref = FeedbackLinearizationPolicy(b); orc = OracleObservation(b.world)
o = b.reset(seed=100)
d, rad, dflow, dom = [], [], [], []
for t in range(400):
    o, r, e, tr = b.step(ref.act(o))
    x = orc.observe()
    if t >= 100:
        d.append(o[..., F["pixel"]] - x[..., F["pixel"]])
        dflow.append(o[..., F["flow"]] - x[..., F["flow"]])
        dom.append(o[..., F["own_motion"]] - x[..., F["own_motion"]])
        p = x[..., F["pixel"]]; rad.append(p / np.linalg.norm(p, axis=-1, keepdims=True))
d, rad, dflow, dom = map(np.array, (d, rad, dflow, dom))
# radial / tangential components of the pixel error
radial = (d * rad).sum(-1); tang = d[..., 0] * -rad[..., 1] + d[..., 1] * rad[..., 0]
print("pixel error |d| mean %.2e" % np.linalg.norm(d, axis=-1).mean())
for f in range(2):
    print(f"follower {f}: radial bias {radial[..., f].mean():+.2e} std {radial[..., f].std():.2e}; "
          f"tangential bias {tang[..., f].mean():+.2e} std {tang[..., f].std():.2e}")
# per-step autocorrelation of the radial error (is it slow = bias-like, or white?)
x = radial - radial.mean(0)
ac = [(x[:-k] * x[k:]).mean() / (x * x).mean() for k in (1, 5, 20)]
print("radial error autocorrelation at lags 1, 5, 20 steps:", np.round(ac, 2))
print("flow error std %.2e, own-motion error std %s" % (dflow.std(), dom.reshape(-1, 2).std(0)))
