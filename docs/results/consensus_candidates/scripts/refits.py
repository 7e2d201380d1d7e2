"""How many refits the default consensus runs per camera-step (NumPy twin), and how many valid points a camera has."""
import numpy as np

from omniform_env import FeedbackLinearizationPolicy, make
from omniform_env.numerics import chi2_quantiles, masked_quantile
from omniform_env.perception import estimators as E

runs, valid = [], []
orig = E._refit


def counting_refit(M, pm, inlier, u_ref, sigma2, tau2, D, chi_inlier, floor, noise_std, n_refits):
    chi_median = chi2_quantiles(0.5, D)
    valid.extend(pm.sum(1).tolist())
    done = np.full(pm.shape[0], n_refits)
    for k in range(n_refits):
        u_new, _ = E._solve_moment_sums(E._weighted_sum(M, inlier), E.REFIT_RIDGE)
        size = inlier.sum(1)
        u_ref = np.where((size >= 2)[:, None, None], u_new, u_ref)
        eb = E.moment_residuals(M, u_ref[:, None])[:, 0]
        med = masked_quantile(eb, inlier, 0.5)
        sigma2 = np.where(size > 2, med / chi_median, sigma2)
        tau2 = E._inlier_threshold(sigma2, chi_inlier, floor)
        new = pm & (eb < tau2[:, None])
        new = np.where((new.sum(1) >= 2)[:, None], new, inlier)
        same = np.all(new == inlier, 1)
        done = np.where(same & (done == n_refits), np.minimum(done, k + 1), done)
        if same.all():
            break
        inlier = new
    runs.extend(done.tolist())   # per camera: the refit after which its inliers stayed (n_refits: never)
    return inlier, u_ref, tau2


E._refit = counting_refit
env = make("random_leader", obs_mode="segmented", sensor={"compiled_pipeline": 0})
for s in range(5):
    obs, _ = env.reset(seed=s)
    pol = FeedbackLinearizationPolicy(env)
    for _ in range(100):
        obs, *_ = env.step(pol(obs))
r = np.array(runs)
print("per camera-step, refits until a fixed point (index 3: not reached):", np.bincount(r), "mean", r.mean())
print("valid points per camera: median", np.median(valid), "min", np.min(valid), "max", np.max(valid))
