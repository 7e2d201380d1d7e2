"""Residual PPO on features observations: eq. (13) through the perception pipeline on the same
observation gives the base action, the Deep Sets network over the points a bounded correction."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from omniform_env import FormationEnv  # noqa: E402
from omniform_env.env.layouts import features_size  # noqa: E402
from omniform_env.evaluation.harness import compare  # noqa: E402
from omniform_env.policies import FeedbackLinearizationPolicy  # noqa: E402
from omniform_env.rl.checkpoints import SB3Policy  # noqa: E402
from omniform_env.rl.config import load_train_config  # noqa: E402
from omniform_env.rl.vec_env import make_sb3_vec_env  # noqa: E402
from omniform_env.vision.config import SensorConfig  # noqa: E402

SCALE = 0.05
RECIPE = "random_leader_features_residual"
ROOT = Path(__file__).resolve().parents[1]


class ConstantModel:
    """SB3's ``predict`` with one fixed action for every row (zero: the residual adds nothing)."""

    def __init__(self, action=(0.0, 0.0)):
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, obs, deterministic=True):
        return np.broadcast_to(self.action, (len(obs), 2)).copy(), None


def test_vec_env_base_action_is_the_reference_on_the_same_observations():
    """In training, the applied action is eq. (13) on the features observation (through the pipeline) + 0.05 a,
    across an autoreset of every world (1 s episodes: the trackers restart on the cue)."""
    venv = make_sb3_vec_env("random_leader", 2, "features", residual_scale=SCALE, duration=1.0)
    shadow = FeedbackLinearizationPolicy(venv.batch)  # its own pipeline, fed the same observations
    assert venv.reference.features is not None and shadow.features is not None
    D = features_size(SensorConfig.from_dict(venv.batch.scenario.sensor))
    obs = venv.reset(seed=3)
    assert obs.shape == (4, D) and venv.action_space.shape == (2,)
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(14):
        a = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        base = shadow.act(venv._obs).astype(np.float64)                    # (W, F, 2)
        venv.step_async(a)
        np.testing.assert_array_equal(venv._actions, base + SCALE * a.reshape(2, 2, 2).astype(np.float64))
        assert np.abs(base).max() > 1e-3                                    # not vacuous: the law acts
        obs, _, done, _ = venv.step_wait()
        dones += int(done.sum())
    assert dones == 4  # every slot ended once (at step 10) and went on from a reset


def test_zero_residual_is_the_reference_exactly_in_the_harness():
    """A residual policy whose network outputs zero runs eq. (13) on features observations bit for bit,
    over two episodes (the harness's reset clears its trackers as the reference's own)."""
    env = FormationEnv("random_leader", obs_mode="features", duration=2.0)
    zero = SB3Policy(ConstantModel(), None, reference=FeedbackLinearizationPolicy(env), residual_scale=SCALE)
    _, traces = compare(env, {"reference": FeedbackLinearizationPolicy(env), "zero_residual": zero}, [100, 101])
    for ref, res in zip(traces["reference"], traces["zero_residual"]):
        np.testing.assert_array_equal(res.command, ref.command)
        np.testing.assert_array_equal(res.image_error, ref.image_error)
    assert np.nanmax(np.abs(traces["reference"][1].command)) > 1e-2


def test_residual_keeps_each_followers_tracker_row_when_one_finishes():
    """Fed dicts of live agents, the residual policy's reference keeps one tracker row per follower
    (as FeedbackLinearizationPolicy does), so a follower that finishes does not shift the other's row."""
    env = FormationEnv("random_leader", obs_mode="features")
    reference = FeedbackLinearizationPolicy(env)
    shifted = SB3Policy(ConstantModel((0.4, -0.2)), None, reference=FeedbackLinearizationPolicy(env),
                        residual_scale=SCALE)
    obs, _ = env.reset(seed=7)
    for p in (reference, shifted):
        p.reset()
    first, second = env.possible_agents
    for t in range(8):
        live = {a: obs[a] for a in env.agents} if t < 4 else {second: obs[second]}  # first "finished" at t = 4
        expected = reference(live)
        got = shifted(live)
        assert list(got) == list(live)
        for a in live:
            np.testing.assert_allclose(got[a], expected[a] + SCALE * np.array([0.4, -0.2]), rtol=0, atol=1e-6)
        obs, *_ = env.step(expected | {a: np.zeros(2, np.float32) for a in env.agents if a not in expected})


def test_residual_features_recipe_trains_and_acts(tmp_path):
    """`train --recipe random_leader_features_residual` for real on a tiny budget: a Deep Sets residual on features."""
    from baseline_scripts import load_baseline

    from omniform_env.rl.checkpoints import checkpoint_policy, load_checkpoint

    cfg = load_train_config(recipe=RECIPE)
    assert (cfg["obs_mode"], cfg["residual_scale"], cfg["policy"]["log_std_init"]) == ("features", SCALE, -3.0)
    assert cfg["normalize"]["obs"] is False and cfg["policy"]["features_extractor"] == "deep_sets"
    load_baseline("train_ppo").main([
        "--recipe", RECIPE, "--out", str(tmp_path), "--total-timesteps", "64",
        "--num-worlds", "1", "--eval-freq", "0", "--no-progress", "--set", "ppo.n_steps=32",
        "--set", "ppo.batch_size=32", "--set", "ppo.n_epochs=1", "--set", "eval.seeds=1",
        "--set", "scenario_overrides.duration=1.0"])
    ck = load_checkpoint(tmp_path)
    assert type(ck.model.policy.features_extractor).__name__ == "DeepSetsExtractor"
    env = FormationEnv("random_leader", obs_mode="features")
    policy = checkpoint_policy(ck, env=env)
    assert policy.residual_scale == SCALE and policy.reference.features is not None
    obs = env.batch.reset(seed=0)[0]
    bare = SB3Policy(ck.model).act(obs)
    base = FeedbackLinearizationPolicy(env).act(obs)
    np.testing.assert_allclose(policy.act(obs), base + SCALE * bare, rtol=0, atol=1e-6)


def test_shipped_residual_features_policy_matches_its_recipe():
    folder = ROOT / "baselines" / "pretrained" / "ppo_residual_random_leader_features"
    if not folder.is_dir():
        pytest.skip("not shipped yet")
    from omniform_env.rl.checkpoints import checkpoint_policy, load_checkpoint

    ck = load_checkpoint(folder)
    saved = {k: v for k, v in ck.config.items() if k != "checkpoint"}
    assert saved == load_train_config(recipe=RECIPE)
    assert ck.model.num_timesteps >= saved["total_timesteps"]  # stopped on its step budget
    env = FormationEnv("random_leader", obs_mode="features")
    actions = checkpoint_policy(ck, env=env).act(env.batch.reset(seed=100)[0])
    assert actions.shape == (2, 2) and np.isfinite(actions).all()
