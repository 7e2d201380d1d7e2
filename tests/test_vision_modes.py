"""Tests of the features / segmented observation modes in closed loop with the reference policy."""

import numpy as np
import pytest
from vision_fixtures import reference_image_errors, vision_batch

from omniform_env import FeedbackLinearizationPolicy, make


def _run(mode, steps, seed=0, **sensor):
    env = make("v_formation", obs_mode=mode, sensor=sensor) if sensor else make("v_formation", obs_mode=mode)
    obs, infos = env.reset(seed=seed)
    policy = FeedbackLinearizationPolicy(env)
    policy.reset()
    errors, valid = [], []
    for _ in range(steps):
        actions = policy(obs)
        assert all(np.all(np.isfinite(a)) for a in actions.values())
        obs, _, term, trunc, infos = env.step(actions)
        assert not any(term.values()), {a: i["termination_code"] for a, i in infos.items()}
        errors.append([infos[a]["image_error"] for a in env.possible_agents])
        if env.obs_mode == "segmented":
            valid.append([obs[a][12] for a in env.possible_agents])
        assert all(np.all(np.isfinite(o)) for o in obs.values())
    return np.array(errors), np.array(valid), env


@pytest.mark.parametrize("mode", ["segmented", "features"])
def test_reference_policy_holds_v_formation_on_vision_observations(mode):
    # 20 s of the paper's run (the flip, then the start of the circle) with default sensor noise
    errors, valid, env = _run(mode, 400)
    after = errors[int(10.0 / env.scenario.dt):]
    assert after.mean() < 0.01 and after.max() < 0.03
    if mode == "segmented":
        assert valid.mean() > 0.9


def _segmented_v_formation_after(steps):
    """The V-formation on segmented observations, no terminations, after ``steps`` reference-policy steps."""
    env = make("v_formation", obs_mode="segmented", termination={"lost": False, "collision": False})
    obs, _ = env.reset(seed=0)
    policy = FeedbackLinearizationPolicy(env)
    for _ in range(steps):
        obs, *_ = env.step(policy(obs))
    return env, policy, obs


def test_validity_drops_when_followed_robot_leaves_view_and_nothing_is_nan():
    env, policy, obs = _segmented_v_formation_after(30)
    assert obs["follower_0"][12] == 1.0
    w = env.world
    saved = w.poses.copy()
    # the leader jumps far out of every camera's annulus for a few steps
    for _ in range(4):
        w.poses[0, 0, :2] = saved[0, 0, :2] + [60.0, 60.0]
        obs, *_ = env.step(policy(obs))
        assert all(o[12] == 0.0 for o in obs.values())
        assert all(np.all(np.isfinite(o)) for o in obs.values())
        actions = policy(obs)
        assert all(np.all(np.isfinite(a)) for a in actions.values())
    # the held estimate is what the policy sees; it repeats the last command meanwhile
    np.testing.assert_allclose(actions["follower_0"] * env.batch.action_scale, obs["follower_0"][13:15], atol=1e-5)


def test_validity_drops_when_followed_robot_is_occluded():
    env, policy, obs = _segmented_v_formation_after(30)
    w = env.world
    # put follower_1 halfway between follower_0 and the leader, moving with the leader
    for _ in range(6):
        w.poses[0, 2, :2] = 0.5 * (w.poses[0, 0, :2] + w.poses[0, 1, :2])
        obs, *_ = env.step(policy(obs))
    assert obs["follower_0"][12] == 0.0
    assert all(np.all(np.isfinite(o)) for o in obs.values())


def test_segmented_mode_partial_reset_in_avision_batch():
    b = vision_batch("segmented", num_worlds=2)
    for _ in range(8):
        obs, *_ = b.step(np.zeros((2, 2, 2)))
    obs = b.reset(mask=np.array([False, True]))
    assert obs.shape == (2, 2, 15) and np.all(np.isfinite(obs))
    assert b.obs_model.tracker.frames.tolist() == [5, 0]


@pytest.mark.parametrize("mode, sensor", [("segmented", {}), ("segmented", {"compiled_pipeline": 1}),
                                          ("features", {}), ("oracle", {})])
def test_a_partial_reset_leaves_the_other_worlds_observations_alone(mode, sensor):
    """Worlds 1 and 2 see the same, bit for bit, whether or not world 0 is reset now and then.

    The pipeline sees each frame once: an observe after a partial reset updates only the
    reset worlds' cameras (before, it updated every camera again, which moved the others'
    state on). A reset of no world gives the others the same again.
    """
    if sensor.get("compiled_pipeline"):
        pytest.importorskip("numba")
    kept, resetting = vision_batch(mode, num_worlds=3, **sensor), vision_batch(mode, num_worlds=3, **sensor)
    rng = np.random.default_rng(0)
    scale = np.array([0.3, 0.2])
    for t in range(24):
        actions = rng.uniform(-1.0, 1.0, (3, 2, 2)) * scale
        a, b = kept.step(actions)[0], resetting.step(actions)[0]
        np.testing.assert_array_equal(a[1:], b[1:])
        if t % 6 == 3:
            again = resetting.reset(mask=np.array([True, False, False]))
            np.testing.assert_array_equal(again[1:], b[1:])
            np.testing.assert_array_equal(resetting.reset(mask=np.zeros(3, bool))[1:], again[1:])


@pytest.mark.parametrize("sensor", [{}, {"compiled_pipeline": 1}])
def test_segmented_partial_reset_measures_only_the_reset_worlds_and_sees_the_same(sensor):
    """After a partial reset the sensor writes only the reset worlds' points (the pipeline reads no others):
    the observations equal those of a batch whose sensor writes every world's."""
    pytest.importorskip("numba")
    fast, full = vision_batch("segmented", num_worlds=3, **sensor), vision_batch("segmented", num_worlds=3, **sensor)
    measure = full.obs_model.tracker.measure
    full.obs_model.tracker.measure = lambda out=None, start=None, worlds=None: measure(out, start)
    rng = np.random.default_rng(1)
    for t in range(16):
        actions = rng.uniform(-1.0, 1.0, (3, 2, 2)) * np.array([0.3, 0.2])
        np.testing.assert_array_equal(fast.step(actions)[0], full.step(actions)[0])
        if t % 5 == 2:
            mask = np.array([True, False, t % 2 == 0])
            np.testing.assert_array_equal(fast.reset(mask=mask), full.reset(mask=mask))


class _NoAssociation:
    """World view for the observation model that refuses the followed robot's true image/motion."""

    forbidden = {"followed_pixel", "followed_point", "followed_position", "external_input"}

    def __init__(self, world):
        self._world = world

    def __getattr__(self, name):
        if name in self.forbidden:
            raise AssertionError(f"observation read world.{name} after reset")
        return getattr(self._world, name)


@pytest.mark.parametrize("mode", ["segmented", "features"])
def test_vision_modes_never_read_the_association_after_reset(mode):
    env = make("v_formation", obs_mode=mode)
    obs, _ = env.reset(seed=0)
    model = env.batch.obs_model
    model.world = model.tracker.world = _NoAssociation(env.world)
    policy = FeedbackLinearizationPolicy(env)
    for _ in range(10):
        obs, *_ = env.step(policy(obs))
    assert all(np.all(np.isfinite(o)) for o in obs.values())


def test_reference_policy_on_segmented_random_leader_with_actuator_limits():
    errors = reference_image_errors(make("random_leader", obs_mode="segmented"), 3, 150)
    assert np.mean(errors[80:]) < 0.01
