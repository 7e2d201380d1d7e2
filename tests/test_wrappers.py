"""RL adapters: SB3VecEnv, the SuperSuit route, the single-agent Gymnasium views."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import omniform_env  # noqa: F401  (registers the ids)
from omniform_env import FormationBatch, FormationEnv
from omniform_env.policies import FeedbackLinearizationPolicy

pytest.importorskip("stable_baselines3")
from stable_baselines3 import PPO  # noqa: E402

from omniform_env.rl import CentralisedFormationEnv, SB3VecEnv, SingleFollowerEnv, make_sb3_vec_env, supersuit_vec_env  # noqa: E402

SHORT = {"duration": 1.0}  # 10 steps at dt 0.1


def _params(model) -> np.ndarray:
    return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])


def _tiny_ppo(venv, seed):
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=seed, device="cpu")
    return model.learn(96)


def test_slots_map_worlds_and_followers():
    venv = make_sb3_vec_env("random_leader", 3)
    assert isinstance(venv, SB3VecEnv) and venv.num_envs == 6
    obs = venv.reset(seed=4)
    assert obs.shape == (6, 15) and obs.dtype == np.float32
    ref = FormationBatch("random_leader", 3).reset(seed=4)
    np.testing.assert_array_equal(obs, ref.reshape(6, 15))
    # slot k = follower k % F of world k // F: slot 3 is follower 1 of world 1
    np.testing.assert_array_equal(obs[3], ref[1, 1])


def test_truncation_autoresets_with_terminal_observation():
    venv = make_sb3_vec_env("random_leader", 2, **SHORT)
    venv.reset(seed=0)
    policy = FeedbackLinearizationPolicy(venv.batch)
    obs = venv.reset(seed=0)
    for t in range(10):
        obs, rew, done, infos = venv.step(policy.act(obs))
        assert done.all() == (t == 9)
    assert all(info["TimeLimit.truncated"] for info in infos)
    assert all(info["terminal_observation"].shape == (15,) for info in infos)
    assert all(info["episode"]["l"] == 10 for info in infos)
    assert not np.array_equal(obs, np.stack([i["terminal_observation"] for i in infos]))
    np.testing.assert_array_equal(venv.batch.world.time, 0.0)


def test_a_termination_ends_its_world_and_leaves_no_dead_slot():
    venv = make_sb3_vec_env("random_leader", 2, termination={"collision": False})
    venv.reset(seed=1)
    actions = np.zeros((4, 2), dtype=np.float32)
    actions[0] = [-1.0, 0.0]  # follower 0 of world 0 backs away until the leader crosses r_max
    for _ in range(200):
        obs, rew, done, infos = venv.step(actions)
        assert venv.batch.world.alive.all()  # never a dead slot
        if done.any():
            break
    assert done.tolist() == [True, True, False, False]
    assert infos[0]["termination_reason"] == "lost_horizon" and not infos[0]["TimeLimit.truncated"]
    assert infos[1]["TimeLimit.truncated"] and "terminal_observation" in infos[1]
    assert rew[0] < -100.0 < rew[1]  # the termination penalty goes to the follower that ended
    assert venv.batch.world.time[0] == 0.0 and venv.batch.world.time[1] > 0.0


def test_ppo_seed_is_reproducible_on_sb3vecenv():
    a = _params(_tiny_ppo(make_sb3_vec_env("random_leader", 2), 3))
    b = _params(_tiny_ppo(make_sb3_vec_env("random_leader", 2), 3))
    c = _params(_tiny_ppo(make_sb3_vec_env("random_leader", 2), 4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_supersuit_route_has_seed_and_matches_the_pettingzoo_env():
    pytest.importorskip("supersuit")
    venv = supersuit_vec_env("random_leader", 2)
    assert venv.num_envs == 4
    a = _params(_tiny_ppo(venv, 5))
    b = _params(_tiny_ppo(supersuit_vec_env("random_leader", 2), 5))
    np.testing.assert_array_equal(a, b)
    venv.seed(7)
    obs = venv.reset()
    env = FormationEnv("random_leader")
    first, _ = env.reset(seed=7)
    np.testing.assert_array_equal(obs[:2], np.stack([first["follower_0"], first["follower_1"]]))
    # copy i is seeded 7 + i, as world i of a batch: the two routes start from the same states
    np.testing.assert_array_equal(obs, make_sb3_vec_env("random_leader", 2).reset(seed=7))


def test_supersuit_route_ends_survivors_as_truncated():
    pytest.importorskip("supersuit")
    venv = supersuit_vec_env("random_leader", 1, termination={"collision": False})
    venv.reset(seed=1)
    actions = np.array([[-1.0, 0.0], [0.0, 0.0]], dtype=np.float32)
    for _ in range(200):
        obs, rew, done, infos = venv.step(actions)
        if done.any():
            break
    assert done.tolist() == [True, True]
    assert not infos[0]["TimeLimit.truncated"] and infos[1]["TimeLimit.truncated"]


@pytest.mark.parametrize("view", ["centralised", "single_follower"])
def test_gymnasium_views_pass_both_checkers(view):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make("omniform_env/RandomLeader-v0", view=view)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    expected = {"centralised": (30,), "single_follower": (15,)}[view]
    assert env.observation_space.shape == expected
    _, info0 = env.reset(seed=0)
    _, _, _, _, info1 = env.step(env.action_space.sample())
    # fresh infos: each step's describe that step, and a caller's edits never reach the env's next ones
    assert info0["time"] == 0.0 and info1["time"] == pytest.approx(0.1)
    assert info0["image_error"].shape == info1["image_error"].shape == (2,)
    assert not np.shares_memory(info0["image_error"], info1["image_error"])
    info1["image_error"][:] = -1.0
    info1["termination_reasons"].append("edited")
    _, _, _, _, info2 = env.step(np.zeros(env.action_space.shape, np.float32))
    assert (info2["image_error"] >= 0).all() and len(info2["termination_reasons"]) == 2
    np.testing.assert_allclose(info2["image_error"], np.linalg.norm(env.unwrapped.batch.image_error()[0], axis=-1))


def test_centralised_view_sums_rewards_and_matches_the_batch():
    env = CentralisedFormationEnv("random_leader")
    obs, _ = env.reset(seed=2)
    batch = FormationBatch("random_leader", 1)
    ref_obs = batch.reset(seed=2)
    np.testing.assert_array_equal(obs, ref_obs.reshape(-1))
    a = np.array([0.3, 0.1, -0.2, 0.0], dtype=np.float32)
    _, reward, *_ = env.step(a)
    _, ref_reward, _, _ = batch.step(a.reshape(1, 2, 2))
    assert reward == pytest.approx(float(ref_reward.sum()))


@pytest.mark.parametrize("view", [CentralisedFormationEnv, SingleFollowerEnv])
def test_views_end_on_termination_and_refuse_to_step_on(view):
    env = view("random_leader", termination={"collision": False})
    env.reset(seed=1)
    backwards = np.zeros(env.action_space.shape, dtype=np.float32)
    backwards[0] = -1.0  # follower 0 (the learner of the single-follower view) drives backwards
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(backwards)
        if terminated or truncated:
            break
    assert terminated and not truncated and info["termination_reasons"][0] == "lost_horizon"
    assert info["image_error"].shape == (2,) and info["world_error"].shape == (2,)
    with pytest.raises(RuntimeError, match="finished episode: call reset"):
        env.step(backwards)
    env.reset(seed=1)
    env.step(backwards)


def test_single_follower_view_others_run_the_reference():
    """With the reference action for the learner too, the view replays the reference run."""
    view = SingleFollowerEnv("random_leader", learner=1)
    obs, _ = view.reset(seed=3)
    env = FormationEnv("random_leader")
    policy = FeedbackLinearizationPolicy(env)
    env_obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs, env_obs["follower_1"])
    for _ in range(20):
        obs, reward, *_ = view.step(policy.act(obs))
        env_obs, env_rew, *_ = env.step(policy(env_obs))
        np.testing.assert_allclose(obs, env_obs["follower_1"], atol=1e-6)
        assert reward == pytest.approx(env_rew["follower_1"], abs=1e-6)
    with pytest.raises(ValueError, match="learner"):
        SingleFollowerEnv("random_leader", learner=2)


def test_reward_shaping_keys_of_the_scenario():
    a = np.zeros((1, 2, 2))
    plain = FormationBatch("random_leader", 1, reward={"effort_weight": 0.0})
    plain.reset(seed=0)
    _, r_lin, _, _ = plain.step(a)
    err = np.linalg.norm(plain.image_error(), axis=-1)
    np.testing.assert_allclose(r_lin, -err)
    shaped = FormationBatch("random_leader", 1, reward={"effort_weight": 0.0, "error_shape": "log",
                                                        "error_scale": 1e-3, "precision_bonus": 2.0})
    shaped.reset(seed=0)
    _, r_log, _, _ = shaped.step(a)
    np.testing.assert_allclose(r_log, -np.log1p(err / 1e-3) + 2.0 * np.exp(-err / 1e-3))
    with pytest.raises(ValueError, match="reward.error_shape"):
        FormationBatch("random_leader", 1, reward={"error_shape": "square"})
    with pytest.raises(ValueError, match="reward.precision_bonus"):
        FormationBatch("random_leader", 1, reward={"precision_bonus": -1.0})


def test_residual_vec_env_with_zero_actions_runs_the_reference():
    """residual_scale: applied action = eq. (13)'s + scale * agent's; zero agent actions = the reference."""
    venv = make_sb3_vec_env("random_leader", 2, residual_scale=0.05)
    obs = venv.reset(seed=1)
    batch = FormationBatch("random_leader", 2)
    ref_obs = batch.reset(seed=1)
    policy = FeedbackLinearizationPolicy(batch)
    for _ in range(5):
        obs, *_ = venv.step(np.zeros((4, 2), np.float32))
        ref_obs, *_ = batch.step(policy.act(ref_obs))
    np.testing.assert_allclose(obs, ref_obs.reshape(4, 15).astype(np.float32), atol=1e-6)
    # a non-zero agent action moves the command by scale * action (limits 1.5: 0.05 * 1.0 * 1.5)
    venv.reset(seed=1)
    batch.reset(seed=1)
    expected = policy.act(batch.obs_model.observe()).astype(np.float64) + 0.05
    venv.step(np.ones((4, 2), np.float32))
    np.testing.assert_allclose(venv.batch.world.follower_inputs().reshape(4, 2),
                               np.clip(expected, -1, 1).reshape(4, 2) * 1.5, atol=1e-9)
    with pytest.raises(ValueError, match="residual_scale"):
        make_sb3_vec_env("random_leader", 2, residual_scale=-1.0)


def test_readme_public_imports_keep_working():
    """The README's imports: the rl layer, and omniform_env.wrappers as its alias."""
    import omniform_env.wrappers as wrappers
    from omniform_env import rl
    from omniform_env.vision import SENSOR_DEFAULTS
    from omniform_env.wrappers import SB3VecEnv as Aliased

    assert Aliased is rl.SB3VecEnv and wrappers.supersuit_vec_env is rl.supersuit_vec_env
    assert set(wrappers.__all__) == set(rl.__all__)
    assert callable(omniform_env.make) and omniform_env.FeedbackLinearizationPolicy is FeedbackLinearizationPolicy
    assert "resolution" in SENSOR_DEFAULTS
    with pytest.raises(AttributeError):
        _ = wrappers.no_such_adapter
