"""The reference policy: eq. (13) closed loop, the paper's V-formation, saturation near singular sets."""

import numpy as np
import pytest

import omniform_env
from omniform_env import FeedbackLinearizationPolicy
from omniform_env.env.layouts import SUMMARY_FIELDS, SUMMARY_SIZE, summary_vector
from omniform_env.evaluation import run_episode
from omniform_env.policies import feedback_linearization


@pytest.fixture(scope="module")
def v_formation_trace():
    env = omniform_env.make("v_formation")
    trace = run_episode(env, FeedbackLinearizationPolicy(env), seed=0)
    return env, trace


def at(trace, t):
    return int(np.argmin(np.abs(trace.time - t)))


def leader_frame_y(trace, t, follower):
    """Follower's lateral position in the leader's frame (positive: leader's left)."""
    k = at(trace, t) + 1  # poses include the initial state
    lx, ly, lth = trace.poses[k, 0]
    fx, fy, _ = trace.poses[k, 1 + follower]
    return -np.sin(lth) * (fx - lx) + np.cos(lth) * (fy - ly)


def test_v_formation_runs_to_the_end(v_formation_trace):
    env, trace = v_formation_trace
    assert trace.reasons == [None, None]
    assert trace.time[-1] == pytest.approx(120.0)


def test_v_formation_followers_swap_sides(v_formation_trace):
    _, trace = v_formation_trace
    # follower_0 (alpha_d = +30 deg: leader seen to its left) ends on the leader's right, and vice versa
    assert leader_frame_y(trace, 0.0, 0) > 1.0 and leader_frame_y(trace, 10.0, 0) < -0.5
    assert leader_frame_y(trace, 0.0, 1) < -1.0 and leader_frame_y(trace, 10.0, 1) > 0.5
    assert leader_frame_y(trace, 120.0, 0) < -1.3 and leader_frame_y(trace, 120.0, 1) > 1.3  # slots: -+1.41


def test_v_formation_flip_needs_unsaturated_speeds_and_crosses_paths(v_formation_trace):
    """docs/paper.md: the paper's gains ask v ~ 9 at the start, and the flip brings the followers together."""
    _, trace = v_formation_trace
    assert np.abs(trace.command[0, :, 0]) == pytest.approx([9.12, 9.12], abs=0.01)
    gap = np.linalg.norm(trace.poses[:, 1, :2] - trace.poses[:, 2, :2], axis=-1)
    assert gap.min() < 2 * 0.15  # closer than two robot radii: a collision for bodies, not for points
    env = omniform_env.make("v_formation", termination={"collision": True})
    assert run_episode(env, FeedbackLinearizationPolicy(env), seed=0).reasons == ["collision", "collision"]


def test_v_formation_image_error_below_1e3(v_formation_trace):
    _, trace = v_formation_trace
    err = trace.image_error
    assert err[0].min() > 0.5  # the flip starts far from the desired pixels
    assert np.all(err[at(trace, 10.0) - 1] < 1e-3)  # settled by t = 10
    # held through the circle (10 <= t < 88) and the final line, after each change of omega_l settles
    circle = (trace.time >= 15.0) & (trace.time < 88.0)
    line = trace.time >= 95.0
    assert err[circle].max() < 1e-3 and err[line].max() < 1e-3
    assert err[at(trace, 87.9)].max() < 1e-5 and err[-1].max() < 1e-5


def test_v_formation_circles_of_different_radii(v_formation_trace):
    _, trace = v_formation_trace
    # the leader's circle: from (5, 0) heading 0 with v / omega = 5, centre (5, 5)
    late = (trace.time > 50.0) & (trace.time < 85.0)
    centre = np.array([5.0, 5.0])
    radii = [np.linalg.norm(trace.poses[1:][late][:, 1 + i, :2] - centre, axis=-1) for i in range(2)]
    leader_r = np.linalg.norm(trace.poses[1:][late][:, 0, :2] - centre, axis=-1)
    assert np.allclose(leader_r, 5.0, atol=1e-6)
    for r in radii:
        assert r.std() < 0.01  # each follower is on a circle about the same centre
    assert radii[0].mean() > 5.5 and radii[1].mean() < 4.5  # outside and inside the leader's
    # the commands agree: v / omega is the radius of curvature
    cmd = trace.command[late]
    assert np.allclose(cmd[:, 0, 0] / cmd[:, 0, 1], radii[0].mean(), rtol=2e-2)
    assert np.allclose(cmd[:, 1, 0] / cmd[:, 1, 1], radii[1].mean(), rtol=2e-2)


def test_closed_loop_error_decays_as_exp_minus_k_t():
    """With exact G d, eq. (13) gives e' = -K e: per axis e(t) = e(0) exp(-k t) (docs/paper.md)."""
    env = omniform_env.make("v_formation", dt=0.002, duration=1.0)
    obs, _ = env.reset(seed=0)
    pol = FeedbackLinearizationPolicy(env)
    e0 = obs["follower_0"][SUMMARY_FIELDS["error"]].astype(float)
    while env.agents:
        obs, *_ = env.step(pol(obs))
    e1 = obs["follower_0"][SUMMARY_FIELDS["error"]].astype(float)
    assert abs(e0[1]) > 0.5
    assert e1[1] == pytest.approx(e0[1] * np.exp(-1.76), rel=0.02)
    assert abs(e1[0]) < 0.01 * abs(e0[1])


def test_feedback_linearization_inverts_eq12():
    from omniform_env.geometry.camera import interaction_matrices

    rng = np.random.default_rng(0)
    p = rng.uniform(0.2, 0.6, (5, 2))
    pd = rng.uniform(0.2, 0.6, (5, 2))
    gd = rng.normal(size=(5, 2))
    u = feedback_linearization(p, pd, gd, 2.5, 1.76, -1.0)
    H, _ = interaction_matrices(p, -1.0)
    pdot = (H @ u[..., None])[..., 0] + gd
    assert np.allclose(pdot, -np.array([2.5, 1.76]) * (p - pd), atol=1e-10)


def make_obs(pixel, desired=(0.6, 0.35), flow=(0.0, 0.0), own=(0.5, 0.0), valid=1.0, last=(0.3, 0.1)):
    return summary_vector(np.array(pixel, float), np.array(flow, float), np.array(own, float),
                          np.array(desired, float), np.zeros(2), valid, np.array(last, float))


@pytest.mark.parametrize("pixel", [[0.0, 0.4], [1e-9, -0.3], [0.3, 1.0 - 1e-12], [1.0, 0.0], [0.0, 0.0]])
def test_policy_saturates_near_singular_sets(pixel):
    env = omniform_env.make("random_leader")  # actuator limits
    pol = FeedbackLinearizationPolicy(env)
    a = pol.act(make_obs(pixel))
    assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
    unsat = FeedbackLinearizationPolicy(omniform_env.make("v_formation"))  # no limits: large but finite
    assert np.all(np.isfinite(unsat.act(make_obs(pixel))))


def test_policy_survives_nan_observations_and_holds_last_command_when_invalid():
    env = omniform_env.make("random_leader")
    pol = FeedbackLinearizationPolicy(env)
    bad = make_obs([np.nan, 0.3])
    assert np.all(np.isfinite(pol.act(bad)))
    a = pol.act(make_obs([0.2, 0.1], valid=0.0, last=(0.75, -0.3)))
    assert np.allclose(a, [0.5, -0.2])


def test_policy_dict_interface_and_errors():
    env = omniform_env.make("wedge")
    obs, _ = env.reset(seed=0)
    pol = FeedbackLinearizationPolicy(env)
    acts = pol(obs)
    assert set(acts) == set(obs) and all(a.shape == (2,) and a.dtype == np.float32 for a in acts.values())
    assert pol({}) == {}
    with pytest.raises(ValueError, match="summary observation layout"):
        pol.act(np.zeros(SUMMARY_SIZE + 1))
    with pytest.raises(ValueError, match="needs env="):
        FeedbackLinearizationPolicy()
    with pytest.raises(ValueError, match=r"k1 \(gain\) must be a finite number > 0\.0, got -1\.0"):
        FeedbackLinearizationPolicy(env, k1=-1.0)
    custom = FeedbackLinearizationPolicy(k1=1.0, k2=1.0, z_ground=-1.0, action_scale=(1.0, 1.0), saturate=True)
    assert custom.act(obs["follower_0"]).shape == (2,)


@pytest.mark.parametrize("scenario", ["column", "wedge", "random_leader"])
def test_reference_policy_holds_every_shipped_formation(scenario):
    env = omniform_env.make(scenario)
    trace = run_episode(env, FeedbackLinearizationPolicy(env), seed=1)
    assert all(r is None for r in trace.reasons)
    late = trace.time > 10.0
    assert np.nanmax(trace.image_error[late]) < 5e-3
