"""Tests of the simulated vision (omniform_env.vision) and the features / segmented observation modes."""

import numpy as np
import pytest

from omniform_env import FeedbackLinearizationPolicy, make
from omniform_env.geometry.camera import interaction_matrices
from omniform_env.env import FormationBatch
from omniform_env.perception import static_ground_consensus
from omniform_env.perception.synthetic import synthetic_flow_scene
from omniform_env.env.layouts import HEADER_FIELDS, HEADER_SIZE
from omniform_env.perception.tracker import VisionPipeline
from omniform_env.vision import SENSOR_DEFAULTS, SensorConfig, point_size


def features_layout(cfg):
    """(K, numbers per point) of a features observation."""
    return cfg.max_features, point_size(cfg)

EXACT = {"pixel_noise_px": 0.0, "quantization_px": 0.0, "outlier_fraction": 0.0, "dropout": 0.0}


# ----------------------------------------------------------------------------- config


def test_sensor_config_defaults_and_validation():
    cfg = SensorConfig.from_dict({})
    assert cfg.as_dict() == {k: v for k, (v, _) in SENSOR_DEFAULTS.items()}
    with pytest.raises(ValueError, match="sensor.bogus"):
        SensorConfig.from_dict({"bogus": 1})
    with pytest.raises(ValueError, match="sensor.window"):
        SensorConfig.from_dict({"window": 0})
    with pytest.raises(ValueError, match="sensor.dropout"):
        SensorConfig.from_dict({"dropout": 1.5})
    with pytest.raises(ValueError, match="sensor.window"):
        SensorConfig.from_dict({"window": 2.5})
    with pytest.raises(ValueError, match="unknown key sensor.bogus"):
        make("v_formation", obs_mode="segmented", sensor={"bogus": 1})


# ----------------------------------------------------------------------------- batched consensus


def test_static_ground_consensus_batched_matches_truth_and_ignores_masked_frames():
    scenes = [synthetic_flow_scene(s, n_background=150, points_per_robot=15) for s in (0, 1)]
    n = min(len(s.labels) for s in scenes)
    pix = np.stack([s.pixels[:n] for s in scenes])
    flows = np.stack([s.flows[:n] for s in scenes])
    truth = np.stack([s.labels[:n] == 0 for s in scenes])
    inlier, u, tau2 = static_ground_consensus(pix, flows, -1.0, rng=0)
    assert inlier.shape == (2, n) and u.shape == (2, 5, 2) and tau2.shape == (2,)
    assert np.mean(inlier == truth) > 0.98
    for b, sc in enumerate(scenes):
        np.testing.assert_allclose(u[b], sc.follower_motion, atol=0.02)
    # a garbage frame that is masked out changes nothing; a masked point is never an inlier
    bad = flows.copy()
    bad[:, :, 2] = 10.0
    fm = np.ones((2, 5), bool)
    fm[:, 2] = False
    mask = np.ones((2, n), bool)
    mask[:, 0] = False
    inl2, u2, _ = static_ground_consensus(pix, bad, -1.0, mask=mask, frame_mask=fm, rng=0)
    assert np.mean(inl2[:, 1:] == truth[:, 1:]) > 0.98 and not inl2[:, 0].any()
    np.testing.assert_allclose(u2[:, [0, 1, 3, 4]], u[:, [0, 1, 3, 4]], atol=0.01)


def test_static_ground_consensus_degenerate():
    inlier, u, _ = static_ground_consensus(np.full((1, 2), 0.5), np.zeros((1, 3, 2)), -1.0)
    assert inlier.tolist() == [True] and np.all(u == 0)
    inlier, u, _ = static_ground_consensus(np.zeros((0, 2)), np.zeros((0, 3, 2)), -1.0)
    assert inlier.shape == (0,) and u.shape == (3, 2)


# ----------------------------------------------------------------------------- pipeline on a synthetic scene


def _features_from_scene(sc, dt):
    """The FeatureSensor layout from a synthetic scene: current pixel, m flows, valid.

    The scene's pixels are fixed over its frames (the infinitesimal model of eq. 3), so the
    pipeline is run with a tiny frame interval dt, for which its per-frame pixels match.
    """
    m = sc.flows.shape[1]
    # the scene's pixels are frame 0's: the current pixel is at the end of the last frame
    current = sc.pixels + dt * sc.flows.sum(1)
    pts = np.concatenate([current, sc.flows.reshape(len(sc.labels), 2 * m), np.ones((len(sc.labels), 1))], -1)
    return pts[None]


def test_pipeline_finds_followed_robot_from_cue_and_estimates_eq_15():
    sc = synthetic_flow_scene(3, flow_noise=0.005, robot_radius=0.15)   # the scenarios' robot size
    cfg = SensorConfig.from_dict({"window": 5})
    pipe = VisionPipeline(-1.0, 1e-3, cfg, batch=1, rng=0)
    pts = _features_from_scene(sc, 1e-3)
    robot = sc.labels == 1
    cue = pts[0, robot, :2].mean(0) + 0.01
    est = pipe.update(pts, [5], cue[None], [True])
    assert est["valid"].tolist() == [True]
    np.testing.assert_allclose(est["pixel"][0], pts[0, robot, :2].mean(0), atol=2e-3)
    np.testing.assert_allclose(est["own_motion"][0], sc.follower_motion[-1], atol=0.05)
    H, G = interaction_matrices(est["pixel"][0], -1.0)
    true_gd = sc.true_flows[robot, -1].mean(0) - H @ sc.follower_motion[-1]
    assert np.linalg.norm(est["leader_term"][0] - true_gd) < 0.01
    # next call without the cue keeps the association by tracking
    est2 = pipe.update(pts, [5], np.zeros((1, 2)), [False])
    np.testing.assert_allclose(est2["pixel"], est["pixel"], atol=1e-3)


def test_pipeline_without_points_is_invalid_and_finite():
    cfg = SensorConfig.from_dict({})
    K, per = features_layout(cfg)
    pipe = VisionPipeline(-1.0, 0.05, cfg, batch=2, rng=0)
    est = pipe.update(np.zeros((2, K, per)), [5, 0], np.full((2, 2), 0.5), [True, True])
    assert est["valid"].tolist() == [False, True]          # at reset the given association counts
    np.testing.assert_allclose(est["pixel"][1], [0.5, 0.5])
    est = pipe.update(np.zeros((2, K, per)), [5, 5], np.zeros((2, 2)), [False, False])
    assert est["valid"].tolist() == [False, False]
    for v in est.values():
        assert np.all(np.isfinite(v))


# ----------------------------------------------------------------------------- sensor in the world


def _batch(mode="features", num_worlds=1, **sensor):
    b = FormationBatch("v_formation", num_worlds, mode, sensor=sensor)
    b.reset(seed=0)
    return b


def test_features_layout_shapes_and_padding():
    b = _batch()
    obs = b.obs_model.observe()
    K, per = features_layout(b.obs_model.config)
    assert obs.shape == (1, 2, HEADER_SIZE + K * per) and obs.dtype == np.float32
    assert b.obs_model.space().shape == (HEADER_SIZE + K * per,)
    for _ in range(7):
        obs, *_ = b.step(np.zeros((1, 2, 2)))
    pts = obs[0, :, HEADER_SIZE:].reshape(2, K, per)
    assert np.all(obs[0, :, HEADER_FIELDS["frames"]] == 5)
    assert np.all(obs[0, :, HEADER_FIELDS["cue_valid"]] == 0)
    valid = pts[..., -1] == 1
    assert valid.sum(1).min() > 50
    assert np.all(pts[~valid] == 0)                                  # explicit zero padding
    r = np.linalg.norm(pts[valid][:, :2], axis=-1)
    sc = b.scenario
    assert r.min() >= sc.r_min - 0.01 and r.max() < sc.r_max + 0.01   # the sensor annulus
    assert np.all(np.isfinite(obs))


def test_features_cue_is_given_only_after_reset():
    b = _batch()
    obs0 = b.reset(seed=1)
    np.testing.assert_allclose(obs0[0, :, HEADER_FIELDS["cue"]], b.world.followed_pixel()[0], atol=1e-6)
    assert np.all(obs0[0, :, HEADER_FIELDS["cue_valid"]] == 1)
    obs1, *_ = b.step(np.zeros((1, 2, 2)))
    assert np.all(obs1[0, :, HEADER_FIELDS["cue"]] == 0) and np.all(obs1[0, :, HEADER_FIELDS["frames"]] == 1)


def test_exact_sensor_flows_match_eq_12_on_the_floor():
    b = _batch(**EXACT)
    u = np.array([0.4, 0.3])
    for _ in range(6):
        obs, *_ = b.step(np.broadcast_to(u / b.action_scale, (1, 2, 2)))
    K, per = features_layout(b.obs_model.config)
    pts = obs[0, 0, HEADER_SIZE:].reshape(K, per).astype(np.float64)
    pts = pts[pts[:, -1] == 1]
    flow = pts[:, 2 + 2 * 4: 2 + 2 * 5]                                # newest frame
    mid = pts[:, :2] - 0.5 * b.scenario.dt * flow
    H, _ = interaction_matrices(mid, -1.0)
    resid = np.linalg.norm(flow - H @ u, axis=-1)
    # most points are floor: eq. (12) with d = 0 holds up to the finite difference (and float32)
    assert np.median(resid) < 1e-3
    assert np.median(resid) < 0.02 * np.median(np.linalg.norm(flow, axis=-1))


def test_point_order_carries_no_label():
    b = _batch(**EXACT)
    seen_positions = []
    K, per = features_layout(b.obs_model.config)
    for _ in range(8):
        obs, *_ = b.step(np.zeros((1, 2, 2)))
        pts = obs[0, 0, HEADER_SIZE:].reshape(K, per)
        seen_positions.append(np.argsort(pts[:, 0])[:5])
    assert len({tuple(p) for p in seen_positions}) > 1             # reshuffled every step


def test_body_hides_floor_behind_it():
    counts = []
    for height in (0.0, 1.0):
        b = _batch(body_height=height, **EXACT)
        # put follower_1 one mirror height in front of follower_0
        b.world.poses[0, 2] = b.world.poses[0, 1] + [np.cos(b.world.poses[0, 1, 2]), np.sin(b.world.poses[0, 1, 2]), 0]
        b.obs_model.reset(np.random.default_rng(0))
        b.obs_model.tracker.measure()
        counts.append(int(b.obs_model.tracker.last_tracked[0, 0].sum()))
    assert counts[1] < counts[0]


# ----------------------------------------------------------------------------- closed loop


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
        assert not any(term.values()), {a: i["termination_reason"] for a, i in infos.items()}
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


def test_validity_drops_when_followed_robot_leaves_view_and_nothing_is_nan():
    env = make("v_formation", obs_mode="segmented", termination={"lost": False, "collision": False})
    obs, _ = env.reset(seed=0)
    policy = FeedbackLinearizationPolicy(env)
    for _ in range(30):
        obs, *_ = env.step(policy(obs))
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
    env = make("v_formation", obs_mode="segmented", termination={"lost": False, "collision": False})
    obs, _ = env.reset(seed=0)
    policy = FeedbackLinearizationPolicy(env)
    for _ in range(30):
        obs, *_ = env.step(policy(obs))
    w = env.world
    # put follower_1 halfway between follower_0 and the leader, moving with the leader
    for _ in range(6):
        w.poses[0, 2, :2] = 0.5 * (w.poses[0, 0, :2] + w.poses[0, 1, :2])
        obs, *_ = env.step(policy(obs))
    assert obs["follower_0"][12] == 0.0
    assert all(np.all(np.isfinite(o)) for o in obs.values())


def test_segmented_mode_partial_reset_in_a_batch():
    b = _batch("segmented", num_worlds=2)
    for _ in range(8):
        obs, *_ = b.step(np.zeros((2, 2, 2)))
    obs = b.reset(mask=np.array([False, True]))
    assert obs.shape == (2, 2, 15) and np.all(np.isfinite(obs))
    assert b.obs_model.tracker.frames.tolist() == [5, 0]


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
    env = make("random_leader", obs_mode="segmented")
    obs, _ = env.reset(seed=3)
    policy = FeedbackLinearizationPolicy(env)
    errors = []
    for _ in range(150):
        obs, _, term, _, infos = env.step(policy(obs))
        assert not any(term.values())
        errors.append([i["image_error"] for i in infos.values()])
    assert np.mean(errors[80:]) < 0.01
