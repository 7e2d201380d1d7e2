"""The Deep Sets features extractor (omniform_env/rl/extractors.py): invariance, masking, shapes, config, PPO."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from gymnasium import spaces  # noqa: E402

from omniform_env.env.layouts import HEADER_SIZE  # noqa: E402
from omniform_env.rl.config import ConfigError, load_train_config  # noqa: E402
from omniform_env.rl.extractors import DEEP_SETS_DEFAULTS, DeepSetsExtractor, check_extractor_config, masked_pool  # noqa: E402

K, M = 8, 5
P = 2 + 2 * M + 1


def _extractor(**kwargs):
    torch.manual_seed(0)
    space = spaces.Box(-np.inf, np.inf, (HEADER_SIZE + K * P,), np.float32)
    kw = dict(DEEP_SETS_DEFAULTS, point_net=[16, 16], **kwargs)
    return DeepSetsExtractor(space, num_points=K, point_size=P, **kw)


def _observations(n=5, n_valid=(8, 5, 1, 0, 3), seed=0):
    """``n`` features observations: a header, then K points, the first n_valid[i] valid, the rest zero padding."""
    rng = np.random.default_rng(seed)
    obs = np.zeros((n, HEADER_SIZE + K * P), np.float32)
    obs[:, :HEADER_SIZE] = rng.normal(size=(n, HEADER_SIZE))
    points = obs[:, HEADER_SIZE:].reshape(n, K, P)
    for i, v in enumerate(n_valid):
        points[i, :v, :2] = rng.uniform(-0.9, 0.9, (v, 2))
        points[i, :v, 2:-1] = rng.normal(0, 0.03, (v, 2 * M))
        points[i, :v, -1] = 1.0
    return torch.as_tensor(obs)


def _points(obs):
    return obs[:, HEADER_SIZE:].reshape(len(obs), K, P)


@pytest.mark.parametrize("pooling", [["mean"], ["max"], ["mean", "max"]])
def test_output_is_invariant_to_the_order_of_the_points(pooling):
    net, obs = _extractor(pooling=pooling), _observations()
    out = net(obs)
    assert out.shape == (5, HEADER_SIZE + 16 * len(pooling)) and net.features_dim == out.shape[1]
    for seed in range(3):
        perm = torch.as_tensor(np.random.default_rng(seed).permutation(K))
        shuffled = obs.clone()
        _points(shuffled)[:] = _points(obs)[:, perm]
        torch.testing.assert_close(net(shuffled), out, rtol=0, atol=1e-6)
    # not vacuous: moving one valid point changes the output of its world only
    moved = obs.clone()
    _points(moved)[0, 0, :2] += 0.3
    diff = (net(moved) - out).abs().amax(dim=1)
    assert diff[0] > 1e-4 and torch.all(diff[1:] == 0)


def test_padding_rows_do_not_contribute():
    net, obs = _extractor(), _observations()
    out = net(obs)
    garbage = obs.clone()
    pts = _points(garbage)
    pad = pts[..., -1] == 0
    pts[..., :-1][pad] = torch.as_tensor(np.random.default_rng(1).normal(0, 5, (int(pad.sum()), P - 1)),
                                         dtype=torch.float32)
    assert pad.sum() == 5 * K - 17
    torch.testing.assert_close(net(garbage), out, rtol=0, atol=0)
    # a world without valid points pools to zeros: its output is the scaled header alone
    assert torch.all(out[3, HEADER_SIZE:] == 0)


def test_masked_pool_values():
    h = torch.tensor([[[1.0, -2.0], [3.0, 4.0], [100.0, 100.0]]])
    valid = torch.tensor([[True, True, False]])
    np.testing.assert_array_equal(masked_pool(h, valid, ("mean", "max")).numpy(), [[2.0, 1.0, 3.0, 4.0]])


def test_header_context_and_field_scales():
    obs = _observations()
    with_ctx, without = _extractor(), _extractor(header_context=False)
    assert with_ctx.point_net[0].in_features == P - 1 + HEADER_SIZE and without.point_net[0].in_features == P - 1
    scaled = _extractor(flow_scale=60.0)
    assert scaled.point_scale[2:].eq(60.0).all() and scaled.point_scale[:2].eq(1.0).all()
    assert not torch.allclose(scaled(obs), with_ctx(obs))
    with pytest.raises(ConfigError, match=r"shape \(30,\).*8 points of 13"):
        DeepSetsExtractor(spaces.Box(-1, 1, (30,)), num_points=K, point_size=P)


@pytest.mark.parametrize("policy, message", [
    ({"features_extractor": "pointnet"}, "policy.features_extractor must be one of deep_sets"),
    ({"features_extractor_kwargs": {"pooling": ["max"]}}, "needs policy.features_extractor"),
    ({"features_extractor": "deep_sets", "features_extractor_kwargs": {"poling": ["max"]}},
     "unknown key policy.features_extractor_kwargs.poling"),
    ({"features_extractor": "deep_sets", "features_extractor_kwargs": {"pooling": ["sum"]}}, "pooling must be"),
    ({"features_extractor": "deep_sets", "features_extractor_kwargs": {"point_net": [0]}}, "point_net must be"),
    ({"features_extractor": "deep_sets", "features_extractor_kwargs": {"flow_scale": -1}}, "flow_scale must be"),
    ({"features_extractor": "deep_sets", "features_extractor_kwargs": {"num_points": 3}}, "sensor block"),
])
def test_bad_extractor_config_is_named(policy, message):
    with pytest.raises(ConfigError, match=message):
        check_extractor_config(policy)


def test_extractor_needs_features_observations():
    with pytest.raises(ConfigError, match="obs_mode is 'segmented'"):
        load_train_config(recipe="random_leader_features", overrides={"obs_mode": "segmented"})
    cfg = load_train_config(recipe="random_leader_features")
    assert cfg["normalize"]["obs"] is False and cfg["policy"]["features_extractor"] == "deep_sets"


def test_ppo_smoke_run_on_features(tmp_path):
    """`train --recipe random_leader_features` for real on a tiny budget; the checkpoint loads and acts."""
    from baseline_scripts import load_baseline

    from omniform_env import FormationEnv
    from omniform_env.rl.checkpoints import checkpoint_policy, load_checkpoint

    load_baseline("train_ppo").main([
        "--recipe", "random_leader_features", "--out", str(tmp_path), "--total-timesteps", "64",
        "--num-worlds", "1", "--eval-freq", "0", "--no-progress", "--set", "ppo.n_steps=32",
        "--set", "ppo.batch_size=32", "--set", "ppo.n_epochs=1", "--set", "eval.seeds=1",
        "--set", "scenario_overrides.duration=1.0"])
    ck = load_checkpoint(tmp_path)
    extractor = ck.model.policy.features_extractor
    assert type(extractor).__name__ == "DeepSetsExtractor" and extractor.num_points == 256
    assert ck.config["recipe"] == "random_leader_features" and ck.normalizer.norm_obs is False
    env = FormationEnv("random_leader", obs_mode="features")
    obs = env.batch.reset(seed=0)[0]
    actions = checkpoint_policy(ck, env=env).act(obs)
    assert actions.shape == (2, 2) and np.isfinite(actions).all()


def test_ego_flow_input_is_zero_on_the_ground():
    """ego_flow: each point's newest flow minus eq. (14)'s ground flow H(p) u_last; 0 for a static point."""
    from omniform_env.env.layouts import HEADER_FIELDS
    from omniform_env.geometry.camera import interaction_matrices

    net, plain = _extractor(ego_flow=True, z_ground=-1.0), _extractor()
    assert net.point_net[0].in_features == plain.point_net[0].in_features + 2
    obs = _observations()
    u = np.array([0.4, -0.3])
    obs[:, HEADER_FIELDS["last_command"]] = torch.as_tensor(u, dtype=torch.float32)
    pts = _points(obs)
    H = interaction_matrices(pts[..., :2].numpy().astype(np.float64), -1.0)[0]
    ground = torch.as_tensor(H @ u, dtype=torch.float32)
    pts[..., P - 3:P - 1] = ground                      # the newest flow of every point: the ground's
    pts[0, 1, P - 3:P - 1] += torch.tensor([0.05, -0.02])  # one moving point
    res = net.ego_flow_residual(obs, pts)
    assert res.shape == (5, K, 2)
    torch.testing.assert_close(res[0, 1], torch.tensor([0.05, -0.02]), rtol=0, atol=1e-6)
    res[0, 1] = 0.0
    assert res.abs().max() < 1e-6
    out = net(obs)
    assert out.shape == (5, HEADER_SIZE + 16 * 2) and torch.isfinite(out).all()


def test_ego_flow_kwargs_only_where_asked():
    from omniform_env.rl.extractors import extractor_policy_kwargs
    from omniform_env.vision.config import SensorConfig

    sensor = SensorConfig.from_dict({})
    plain = extractor_policy_kwargs({"features_extractor": "deep_sets"}, sensor, "features", -1.0)
    assert "ego_flow" not in plain["features_extractor_kwargs"] and "z_ground" not in plain["features_extractor_kwargs"]
    ego = extractor_policy_kwargs({"features_extractor": "deep_sets", "features_extractor_kwargs": {"ego_flow": True}},
                                  sensor, "features", -0.8)
    assert ego["features_extractor_kwargs"]["z_ground"] == -0.8
    with pytest.raises(ConfigError, match="ego_flow must be true or false"):
        check_extractor_config({"features_extractor": "deep_sets", "features_extractor_kwargs": {"ego_flow": 1}})
