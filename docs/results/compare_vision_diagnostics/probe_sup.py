"""Supervised probe: can the Deep Sets extractor locate the followed robot in a features observation?

Observations from reference-driven runs (actions from the oracle observation of the same worlds);
target: the true image error e = p - p_d of the followed robot. A Deep Sets network + linear head
trained by regression; its test error is compared with the segmented pipeline's pixel error.
"""
import time
import numpy as np, torch
from gymnasium import spaces
from omniform_env.env.batch import TaskSpec
from omniform_env.env.layouts import SUMMARY_FIELDS as F
from omniform_env.env.modes import OracleObservation
from omniform_env.policies.reference import FeedbackLinearizationPolicy
from omniform_env.rl.config import DEEP_SETS_DEFAULTS
from omniform_env.rl.extractors import DeepSetsExtractor
torch.set_num_threads(1); torch.manual_seed(0)
W = 16
b = TaskSpec.of("random_leader", "features").batch(W)
orc = OracleObservation(b.world)
ref = FeedbackLinearizationPolicy(TaskSpec.of("random_leader", "oracle").batch(1))
o = b.reset(seed=500); X, Y, WID = [], [], []; rng = np.random.default_rng(0)
for t in range(300):
    x = orc.observe()
    if t >= 20 and t % 2 == 0:
        X.append(o.copy()); Y.append(x[..., F["error"]].copy()); WID.append(np.broadcast_to(np.arange(W)[:, None], (W, 2)))
    o, *_ = b.step(np.clip(ref.act(x) + rng.normal(0, 0.5, (W, 2, 2)), -1, 1))
X = torch.as_tensor(np.concatenate(X).reshape(-1, o.shape[-1])); Y = torch.as_tensor(np.concatenate(Y).reshape(-1, 2)).float()
WID = np.concatenate(WID).reshape(-1)
tr, te = torch.as_tensor(WID < 12), torch.as_tensor(WID >= 12)
print("samples", len(X), "train", int(tr.sum()), "test", int(te.sum()), "target std", Y.std(0).numpy())
space = spaces.Box(-np.inf, np.inf, (X.shape[1],), np.float32)
for net in ([32],):
    torch.manual_seed(0)
    ext = DeepSetsExtractor(space, num_points=256, point_size=13, **dict(DEEP_SETS_DEFAULTS, point_net=net))
    head = torch.nn.Sequential(torch.nn.Linear(ext.features_dim, 64), torch.nn.Tanh(), torch.nn.Linear(64, 2))
    opt = torch.optim.Adam(list(ext.parameters()) + list(head.parameters()), 1e-3)
    Xtr, Ytr = X[tr], Y[tr]; t0 = time.perf_counter()
    for it in range(1500):
        idx = torch.randint(len(Xtr), (128,))
        loss = ((head(ext(Xtr[idx])) - Ytr[idx] * 100) ** 2).mean()  # target in 1e-2 units
        opt.zero_grad(); loss.backward(); opt.step()
    with torch.no_grad():
        pred = head(ext(X[te])) / 100
    err = (pred - Y[te]).norm(dim=1).mean().item()
    base = (Y[te] - Y[tr].mean(0)).norm(dim=1).mean().item()
    print(f"point_net {net}: test |e_hat - e| {err:.2e} (predicting the mean: {base:.2e}), {time.perf_counter() - t0:.0f}s",
          flush=True)
