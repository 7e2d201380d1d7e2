"""Tests of the perception pipeline on tracked points: static-ground consensus and the VisionPipeline."""

import numpy as np

from omniform_env.geometry.camera import interaction_matrices
from omniform_env.perception import static_ground_consensus
from omniform_env.perception.synthetic import synthetic_flow_scene
from omniform_env.perception.tracker import VisionPipeline
from omniform_env.vision import SensorConfig, point_size


def features_layout(cfg):
    """(K, numbers per point) of a features observation."""
    return cfg.max_features, point_size(cfg)

EXACT = {"pixel_noise_px": 0.0, "quantization_px": 0.0, "outlier_fraction": 0.0, "dropout": 0.0}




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
