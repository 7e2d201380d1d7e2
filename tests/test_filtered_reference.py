"""The filtered reference (eq. 13 on a Kalman filter of the pixel and G d): its prediction, its memory, its errors."""

from __future__ import annotations

import numpy as np
import pytest

from omniform_env import FormationEnv
from omniform_env.env.layouts import SUMMARY_FIELDS, SUMMARY_SIZE
from omniform_env.evaluation.harness import EvalSettings, evaluate, make_policy
from omniform_env.geometry.camera import image_velocity_terms
from omniform_env.policies import FeedbackLinearizationPolicy, FilteredReferencePolicy


def _obs(pixel, flow=(0.0, 0.0), own=(0.0, 0.0), desired=(0.3, 0.2), valid=1.0, last=(0.5, 0.1)):
    o = np.zeros(SUMMARY_SIZE)
    o[SUMMARY_FIELDS["pixel"]], o[SUMMARY_FIELDS["flow"]] = pixel, flow
    o[SUMMARY_FIELDS["own_motion"]], o[SUMMARY_FIELDS["desired"]] = own, desired
    o[SUMMARY_FIELDS["error"]] = np.subtract(pixel, desired)
    o[SUMMARY_FIELDS["valid"]], o[SUMMARY_FIELDS["last_command"]] = valid, last
    return o[None]


def test_first_observation_gives_the_reference_action():
    """At its first measurement the filter starts at it, so the command is eq. (13)'s on that observation."""
    env = FormationEnv("random_leader", obs_mode="segmented")
    o = _obs([0.4, 0.25], flow=[0.01, -0.02], own=[0.3, 0.05])
    expected = FeedbackLinearizationPolicy(env).act(o)
    np.testing.assert_allclose(FilteredReferencePolicy(env).act(o), expected, rtol=1e-6, atol=1e-7)


def test_an_unmeasured_step_follows_eq_12_prediction():
    """Predicting by the command, an unmeasured step moves the pixel by dt (H(p) u_f + g): eq. (12)'s closed form."""
    env = FormationEnv("random_leader", obs_mode="segmented")
    pol = FilteredReferencePolicy(env, prediction="command")
    p0, own, flow = np.array([0.4, 0.25]), np.array([0.3, 0.05]), np.array([0.01, -0.02])
    pol.act(_obs(p0, flow=flow, own=own))
    g = pol._state[0, 2:].copy()
    u = np.array([0.6, -0.2])
    pol.act(_obs([0.0, 0.0], valid=0.0, last=u))
    Hu, _ = image_velocity_terms(p0, -1.0, u, np.zeros(3))
    np.testing.assert_allclose(pol._state[0, :2], p0 + env.scenario.dt * (Hu + g), rtol=1e-12)
    np.testing.assert_allclose(pol._state[0, 2:], g, rtol=0, atol=0)


def test_the_flow_prediction_moves_the_pixel_by_the_measured_flow():
    """Predicting by the flow, the prior is p + dt flow; a measurement there leaves the pixel at it."""
    env = FormationEnv("random_leader", obs_mode="segmented")
    pol = FilteredReferencePolicy(env)
    p0, flow = np.array([0.4, 0.25]), np.array([0.02, -0.01])
    pol.act(_obs(p0, flow=flow))
    p1 = p0 + env.scenario.dt * flow
    pol.act(_obs(p1, flow=flow))
    np.testing.assert_allclose(pol._state[0, :2], p1, rtol=0, atol=1e-15)
    pol.act(_obs([0.0, 0.0], flow=flow, valid=0.0))  # unmeasured: its flow is not trusted either
    np.testing.assert_allclose(pol._state[0, :2], p1, rtol=0, atol=1e-15)


def test_noisy_pixels_are_smoothed():
    """A fixed pixel measured with white noise: the filtered pixel's spread is well below the noise's."""
    env = FormationEnv("random_leader", obs_mode="segmented")
    pol = FilteredReferencePolicy(env)
    rng = np.random.default_rng(0)
    truth, est = np.array([0.4, 0.25]), []
    for _ in range(400):
        pol.act(_obs(truth + rng.normal(0, 5e-3, 2), last=(0.0, 0.0)))
        est.append(pol._state[0, :2].copy())
    spread = np.std(np.array(est[100:]), axis=0)
    assert np.all(spread < 0.5 * 5e-3), spread


def test_reset_forgets_and_rows_are_kept_per_follower():
    env = FormationEnv("random_leader", obs_mode="segmented")
    pol = FilteredReferencePolicy(env)
    a, b = env.possible_agents
    pol({a: _obs([0.4, 0.25])[0], b: _obs([-0.3, 0.2])[0]})
    state_b = pol._state[1].copy()
    pol({a: _obs([0.41, 0.25])[0]})  # b has finished: its row is carried, not stepped
    np.testing.assert_array_equal(pol._state[1], state_b)
    pol.reset([0])
    assert not pol._started[0] and pol._started[1]
    pol.reset()
    assert len(pol._started) == 0


def test_holds_the_v_formation_on_oracle_observations():
    env = FormationEnv("v_formation")
    r, _ = evaluate(env, make_policy("filtered_reference", env), [0], EvalSettings(transient=10.0))
    assert r["summary"]["success_rate"] == 1.0
    assert r["summary"]["image_error_after_transient"]["mean"] < 1e-3


def test_on_features_observations_it_runs_the_pipeline_first():
    """On features observations the filter reads the pipeline's summary: the same actions as on segmented ones."""
    seg, feat = (FormationEnv("random_leader", obs_mode=m) for m in ("segmented", "features"))
    a, b = FilteredReferencePolicy(seg), FilteredReferencePolicy(feat)
    obs_s, _ = seg.reset(seed=4)
    obs_f, _ = feat.reset(seed=4)
    for _ in range(15):
        act_s, act_f = a(obs_s), b(obs_f)
        for agent in act_s:
            np.testing.assert_allclose(act_f[agent], act_s[agent], atol=1e-4)
        obs_s, *_ = seg.step(act_s)
        obs_f, *_ = feat.step(act_s)
    b.reset()
    assert b.features.pipeline.batch == 0


@pytest.mark.parametrize("build, message", [
    (lambda env: FilteredReferencePolicy(env, pixel_noise=-1.0), "pixel_noise"),
    (lambda env: FilteredReferencePolicy(env, leader_term_drift=np.nan), "leader_term_drift"),
    (lambda env: FilteredReferencePolicy(None), "env="),
    (lambda env: FilteredReferencePolicy(env, prediction="magic"), "magic"),
    (lambda env: FilteredReferencePolicy(env).act(np.zeros((2, 7))), "shape"),
    (lambda env: FilteredReferencePolicy(env).filtered_observations(np.zeros(15)), "shape"),
])
def test_bad_arguments_name_the_value(build, message):
    env = FormationEnv("random_leader", obs_mode="segmented")
    with pytest.raises(ValueError, match=message):
        build(env)


def test_filtered_observations_agree_with_eq_13_on_them():
    """The reference policy on the filtered observations gives the filtered reference's action (the fields agree)."""
    env = FormationEnv("random_leader", obs_mode="segmented")
    a, b = FilteredReferencePolicy(env), FilteredReferencePolicy(env)
    ref = FeedbackLinearizationPolicy(env)
    rng = np.random.default_rng(1)
    for _ in range(5):
        o = _obs([0.4, 0.25] + rng.normal(0, 1e-2, 2), flow=rng.normal(0, 1e-2, 2), own=[0.3, 0.05])
        filtered = a.filtered_observations(o)
        np.testing.assert_allclose(ref.act(filtered), b.act(o), rtol=1e-4, atol=1e-5)
