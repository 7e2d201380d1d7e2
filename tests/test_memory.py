"""Policies with memory: frame stacking, the filter in front of a policy, and recurrent PPO's per-follower state."""

import importlib.util
import json

import numpy as np
import pytest
import yaml

pytest.importorskip("stable_baselines3")

from gymnasium import spaces  # noqa: E402

from omniform_env.env.parallel import FormationEnv  # noqa: E402
from omniform_env.policies.filtered import FilteredReferencePolicy  # noqa: E402
from omniform_env.rl.checkpoints import SB3Policy, checkpoint_policy, load_checkpoint, save_checkpoint  # noqa: E402
from omniform_env.rl.config import ConfigError, load_train_config  # noqa: E402
from omniform_env.rl.memory import FilterMemory, FrameStack, check_memory_config, memory_space  # noqa: E402
from omniform_env.rl.training import build_model, make_training_env  # noqa: E402
from omniform_env.rl.vec_env import make_sb3_vec_env  # noqa: E402

recurrent = pytest.mark.skipif(importlib.util.find_spec("sb3_contrib") is None,
                               reason="sb3-contrib (extra recurrent) not installed")


def _box(n):
    return spaces.Box(-np.inf, np.inf, (n,), np.float32)


# ----------------------------------------------------------------------------- frame stacking


def test_frame_stack_fills_with_the_first_observation_then_rolls_oldest_first():
    m = FrameStack(_box(2), 3)
    assert m.observation_space.shape == (6,)
    a = np.array([[1, 2], [3, 4]], np.float32)
    np.testing.assert_array_equal(m.step(a), [[1, 2, 1, 2, 1, 2], [3, 4, 3, 4, 3, 4]])
    np.testing.assert_array_equal(m.step(a + 10), [[1, 2, 1, 2, 11, 12], [3, 4, 3, 4, 13, 14]])
    out = m.step(a + 20)
    np.testing.assert_array_equal(out[0], [1, 2, 11, 12, 21, 22])


def test_frame_stack_resets_and_steps_only_the_given_rows():
    m = FrameStack(_box(1), 2)
    m.step(np.array([[1.0], [2.0]]))
    m.step(np.array([[3.0], [4.0]]))
    m.reset(np.array([False, True]))
    out = m.step(np.array([[5.0], [6.0]]))
    np.testing.assert_array_equal(out, [[3, 5], [6, 6]])          # row 1 started again at its new observation
    out = m.step(np.array([[7.0], [8.0]]), rows=np.array([True, False]))
    np.testing.assert_array_equal(out, [[5, 7], [6, 6]])          # row 1 kept its frames
    with pytest.raises(ValueError, match="holds 2 rows"):
        m.step(np.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"\(B, 1\)"):
        m.step(np.zeros((2, 4)))


# ----------------------------------------------------------------------------- the filter as memory


def _segmented_env():
    return FormationEnv("random_leader", obs_mode="segmented")


def test_filter_memory_gives_the_filtered_references_observations_and_keeps_rows_it_does_not_step():
    env = _segmented_env()
    obs, _ = env.reset(seed=3)
    mem = FilterMemory(env, env.observation_space(env.agents[0]))
    ref = FilteredReferencePolicy(env)
    for _ in range(20):
        o = np.stack([obs[a] for a in env.agents])
        np.testing.assert_array_equal(mem.step(o), ref.filtered_observations(o))
        obs, *_ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    o = np.stack([obs[a] for a in env.agents])
    before = mem.step(o)
    after = mem.step(o * 1.1, rows=np.array([True, False]))
    np.testing.assert_array_equal(after[1], before[1])             # row 1 not stepped: its output and state kept
    assert not np.array_equal(after[0], before[0])
    with pytest.raises(ValueError, match="summary layout"):
        FilterMemory(env, _box(8))


# ----------------------------------------------------------------------------- in the vector env


def test_sb3_vec_env_stacks_per_slot_and_restarts_the_memory_of_restarted_worlds():
    venv = make_sb3_vec_env("random_leader", 2, "oracle", memory={"kind": "frame_stack", "frames": 3})
    assert venv.observation_space.shape == (45,)
    obs = venv.reset(seed=0)
    np.testing.assert_array_equal(obs[:, :15], obs[:, 30:])       # the first observation fills every frame
    prev = obs
    restarted = 0
    for _ in range(400):
        obs, _, done, infos = venv.step(np.ones((venv.num_envs, 2), np.float32))   # drive: worlds end
        for k in range(venv.num_envs):
            if done[k]:
                restarted += 1
                term = infos[k]["terminal_observation"]
                np.testing.assert_array_equal(term[:30], prev[k, 15:])   # the terminal one is stacked, too
                np.testing.assert_array_equal(obs[k, :15], obs[k, 30:])  # a fresh start
            else:
                np.testing.assert_array_equal(obs[k, :30], prev[k, 15:])  # rolled by one frame
        prev = obs
    assert restarted > 0


@recurrent
def test_a_recurrent_policy_sees_exactly_what_a_feed_forward_one_sees():
    plain = make_sb3_vec_env("random_leader", 2, "segmented")
    cfg = load_train_config(recipe="random_leader_segmented", overrides={
        "algorithm": "recurrent_ppo", "num_worlds": 2, "policy": {"lstm_hidden_size": 8},
        "ppo": {"n_steps": 8, "batch_size": 16}})
    venv = make_training_env(cfg)
    model = build_model(cfg, venv)
    assert model.observation_space == plain.observation_space
    assert type(model).__name__ == "RecurrentPPO"


# ----------------------------------------------------------------------------- recurrent state per follower


def _recurrent_model(num_worlds=1, hidden=8):
    cfg = load_train_config(overrides={"algorithm": "recurrent_ppo", "num_worlds": num_worlds,
                                       "policy": {"lstm_hidden_size": hidden}, "normalize": {"obs": False},
                                       "ppo": {"n_steps": 8, "batch_size": 8}})
    venv = make_training_env(cfg)
    return cfg, venv, build_model(cfg, venv)


@recurrent
def test_recurrent_state_is_kept_per_follower_and_reset_with_the_episode():
    cfg, venv, model = _recurrent_model()
    env = FormationEnv("random_leader")
    policy = SB3Policy(model, agents=env.possible_agents)
    rng = np.random.default_rng(0)
    seq = rng.normal(size=(6, 2, 15)).astype(np.float32)
    first = [policy.act(o) for o in seq]
    # each row alone gives the same actions: no row's state leaks into another's
    for row in range(2):
        alone = SB3Policy(model)
        np.testing.assert_allclose([alone.act(o[row:row + 1])[0] for o in seq], [a[row] for a in first], atol=1e-6)
    # the state matters (the LSTM remembers), and reset() starts it afresh
    assert not np.allclose(first[-1], SB3Policy(model).act(seq[-1]))
    policy.reset()
    np.testing.assert_allclose([policy.act(o) for o in seq], first, atol=1e-6)


@recurrent
def test_a_finished_followers_state_is_carried_not_stepped():
    cfg, venv, model = _recurrent_model()
    env = FormationEnv("random_leader")
    a, b = env.possible_agents
    policy = SB3Policy(model, agents=env.possible_agents)
    obs = {a: np.full(15, 0.1, np.float32), b: np.full(15, -0.2, np.float32)}
    policy(obs)
    policy({a: obs[a]})                        # b has finished: its row is carried
    twin = SB3Policy(model, agents=env.possible_agents)
    twin(obs)
    np.testing.assert_allclose(policy(obs)[b], twin(obs)[b], atol=1e-6)
    with pytest.raises(ValueError, match="unknown agents"):
        policy({"follower_9": obs[a]})


def test_a_residual_behind_the_filter_is_the_filtered_reference_with_a_zero_correction():
    from omniform_env.env.batch import FormationBatch

    venv = make_sb3_vec_env("random_leader", 2, "segmented", residual_scale=0.05, memory={"kind": "filter"})
    batch = FormationBatch("random_leader", 2, "segmented")
    ref = FilteredReferencePolicy(batch)
    venv.reset(seed=4)
    obs = batch.reset(seed=4)
    for _ in range(40):
        venv.step(np.zeros((venv.num_envs, 2), np.float32))
        actions = ref.act(obs.reshape(venv.num_envs, -1)).reshape(2, -1, 2)
        np.testing.assert_allclose(venv._actions, actions, atol=2e-6)    # eq. (13) on the float32 filter output
        obs, *_ = batch.step(actions)
    # not on the raw estimates: eq. (13) there gives other actions
    from omniform_env.policies.reference import FeedbackLinearizationPolicy
    raw = FeedbackLinearizationPolicy(batch).act(obs)
    assert np.abs(raw - ref.act(obs.reshape(venv.num_envs, -1)).reshape(raw.shape)).max() > 1e-3


# ----------------------------------------------------------------------------- checkpoints and config


@pytest.mark.parametrize("overrides", [
    {"memory": {"kind": "frame_stack", "frames": 2}},
    {"memory": {"kind": "filter"}, "obs_mode": "segmented"},
    {"memory": {"kind": "filter"}, "obs_mode": "segmented", "residual_scale": 0.05},
    pytest.param({"algorithm": "recurrent_ppo", "policy": {"lstm_hidden_size": 8}}, marks=recurrent),
])
def test_a_checkpoint_runs_behind_the_memory_it_was_trained_with(tmp_path, overrides):
    ppo = {"n_steps": 8, "batch_size": 16}
    cfg = load_train_config(overrides=dict(overrides, num_worlds=2, ppo=ppo))
    venv = make_training_env(cfg)
    model = build_model(cfg, venv)
    folder = save_checkpoint(model, venv, cfg, tmp_path / "ck")
    manifest = json.loads((folder / "manifest.json").read_text())
    for key in ("memory", "algorithm"):
        assert (key in manifest["trained_for"]) == (key in overrides)
    ck = load_checkpoint(folder)
    assert type(ck.model.policy) is type(model.policy)
    env = FormationEnv("random_leader", obs_mode=cfg.get("obs_mode") or "oracle")
    policy = checkpoint_policy(ck, env=env)
    kind = overrides.get("memory", {}).get("kind")
    names = {"frame_stack": "FrameStack", "filter": "FilterMemory", None: "NoneType"}
    assert type(policy.memory).__name__ == names[kind]
    assert policy.recurrent == ("algorithm" in overrides)
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        actions = policy(obs)
        assert set(actions) == set(obs) and all(np.isfinite(v).all() for v in actions.values())
        obs, *_ = env.step(actions)
    # the memory is part of what the policy was trained for: removing it from the config is refused
    saved = yaml.safe_load((folder / "config.yaml").read_text())
    saved.pop("memory", None)
    saved.pop("algorithm", None)
    (saved.get("policy") or {}).pop("lstm_hidden_size", None)
    (folder / "config.yaml").write_text(yaml.safe_dump(saved))
    if overrides.keys() & {"memory", "algorithm"}:
        with pytest.raises(ConfigError, match="refused"):
            load_checkpoint(folder)


@pytest.mark.parametrize("overrides, message", [
    ({"memory": {"kind": "lstm"}}, "memory.kind"),
    ({"memory": {"kind": "frame_stack", "frames": 0}}, "memory.frames"),
    ({"memory": {"kind": "frame_stack", "frames": True}}, "memory.frames"),
    ({"memory": {"kind": "frame_stack", "size": 3}}, "memory.size"),
    ({"memory": "filter"}, "memory must be a mapping"),
    ({"memory": {"kind": "filter"}, "obs_mode": "features"}, "memory.kind filter"),
    ({"algorithm": "sac"}, "algorithm"),
    ({"policy": {"lstm_hidden_size": 8}}, "policy.lstm_hidden_size"),
    ({"memory": {"kind": "frame_stack"}, "cloning": {"timesteps": 100}}, "cloning"),
])
def test_bad_memory_settings_are_refused_by_name(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_train_config(overrides=overrides)


def test_frame_stack_with_a_points_extractor_is_refused():
    with pytest.raises(ConfigError, match="frame_stack with policy.features_extractor"):
        load_train_config(recipe="random_leader_features", overrides={"memory": {"kind": "frame_stack"}})


def test_memory_space_and_defaults():
    assert check_memory_config(None) == {"kind": "none", "frames": 4}
    assert memory_space({"kind": "frame_stack", "frames": 5}, _box(15)).shape == (75,)
    assert memory_space({"kind": "filter"}, _box(15)).shape == (15,)
