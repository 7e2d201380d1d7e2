"""The PettingZoo environment: PettingZoo's own tests, infos, action checks, termination, batching."""

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import omniform_env
from omniform_env import FeedbackLinearizationPolicy, FormationBatch, FormationEnv, load_scenario
from omniform_env.env import TaskSpec
from omniform_env.env.layouts import SUMMARY_FIELDS
from omniform_env.geometry.camera import interaction_matrices

IDS = omniform_env.task_ids()


@pytest.mark.parametrize("task_id", IDS)
def test_pettingzoo_parallel_api(task_id):
    parallel_api_test(pettingzoo.make("parallel", task_id), num_cycles=300)


def _seeded_run(task_id, seed, steps=300):
    """Every observation, reward, termination, truncation and info of ``steps`` seeded steps (random actions)."""
    env = pettingzoo.make("parallel", task_id)
    actions_rng = np.random.default_rng(1234)  # the same action stream for every run
    obs, infos = env.reset(seed=seed)
    record = [(obs, infos)]
    for _ in range(steps):
        if not env.agents:
            obs, infos = env.reset()  # the next episode draws from the env's own generator
            record.append((obs, infos))
            continue
        record.append(env.step({a: actions_rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}))
    return record


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b


@pytest.mark.parametrize("task_id", IDS)
def test_pettingzoo_seed(task_id):
    """PettingZoo's seed test, then a real one: 300 seeded steps (episodes ending and resetting) repeat exactly.

    PettingZoo 1.27's ``parallel_seed_test`` compares one step only.
    """
    parallel_seed_test(lambda: pettingzoo.make("parallel", task_id), num_cycles=300)
    a, b = _seeded_run(task_id, 7), _seeded_run(task_id, 7)
    assert len(a) == 301 and _same(a, b)
    sc = pettingzoo.make("parallel", task_id).scenario
    random_task = sc.init_noise_xy > 0 or any(l_.schedule is None for l_ in sc.leaders)
    assert _same(a, _seeded_run(task_id, 8)) is not random_task  # another seed: another run where draws exist


def test_random_scenario_depends_on_seed():
    env = omniform_env.make("random_leader")
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    c, _ = env.reset(seed=1)
    assert not np.allclose(a["follower_0"], b["follower_0"])
    assert np.array_equal(a["follower_0"], c["follower_0"])


def test_spaces_cached_and_identical():
    env = omniform_env.make("wedge")
    assert env.observation_space("follower_0") is env.observation_space("follower_0")
    assert all(env.observation_space(a) == env.observation_space("follower_0") for a in env.possible_agents)
    assert all(env.action_space(a) == env.action_space("follower_0") for a in env.possible_agents)
    assert env.action_space("follower_0").shape == (2,)
    assert env.observation_space("follower_0").dtype == np.float32


def test_infos_are_fresh_and_complete():
    env = omniform_env.make("v_formation")
    obs, infos0 = env.reset(seed=0)
    assert infos0["follower_0"] is not infos0["follower_1"]
    _, _, _, _, infos1 = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    for a in env.possible_agents:
        assert infos1[a] is not infos0[a]
        assert set(infos1[a]) >= {"image_error", "world_error", "pose", "command", "time", "termination_code"}
        assert infos1[a]["pose"].shape == (3,) and infos1[a]["command"].shape == (2,)
    assert infos1["follower_0"]["time"] == pytest.approx(0.05)
    # the flip starts with each follower in the other's slot: world error = distance between slots
    assert infos0["follower_0"]["world_error"] == pytest.approx(2 * 2 * np.sqrt(2) * np.sin(np.pi / 6))


def test_task_spec_is_the_one_home_of_scenario_obs_mode_and_overrides():
    cfg = {"scenario": "random_leader", "obs_mode": None, "scenario_overrides": {"dt": 0.05, "duration": 2.0}}
    task = TaskSpec.from_config(cfg)
    assert task == TaskSpec.of("random_leader", dt=0.05, duration=2.0)
    assert task.obs_mode == "oracle" and task.scenario.num_steps == 40
    assert TaskSpec.of(task) is task
    with pytest.raises(ValueError, match="TaskSpec is complete"):
        TaskSpec.of(task, dt=0.1)
    with pytest.raises(ValueError, match="unknown key rewrd"):
        TaskSpec.from_config(dict(cfg, scenario_overrides={"rewrd": {}}))
    # every front end builds the same batch from the spec as from the triple
    a, b = task.batch(2), FormationBatch("random_leader", 2, None, dt=0.05, duration=2.0)
    np.testing.assert_array_equal(a.reset(seed=3), b.reset(seed=3))
    env = omniform_env.make(task)
    assert env.batch.task is task and env.scenario.dt == 0.05


def test_batch_info_records_are_per_world_and_follower():
    """One builder: record k is follower k % F of world k // F, the same numbers the env reports."""
    batch = FormationBatch("random_leader", num_worlds=3)
    batch.reset(seed=4)
    batch.step(np.full((3, 2, 2), 0.3))
    records = batch.infos()
    assert len(records) == 6 and records[0] is not records[1]
    err = np.linalg.norm(batch.image_error(), axis=-1)
    for k, rec in enumerate(records):
        w, f = divmod(k, 2)
        assert rec["image_error"] == err[w, f]
        np.testing.assert_array_equal(rec["pose"], batch.world.poses[w, batch.world.follower_index[f]])
        np.testing.assert_allclose(rec["command"], [0.45, 0.45])
        assert rec["time"] == pytest.approx(0.1) and rec["termination_reason"] is None
    assert list(batch.infos(("time", "image_error"))[5]) == ["time", "image_error"]
    with pytest.raises(ValueError, match="unknown info key 'pos'"):
        batch.infos(("pos",))


def test_batch_tracks_running_episodes_for_the_one_guard():
    batch = FormationBatch("v_formation", num_worlds=2, duration=0.1)
    with pytest.raises(RuntimeError, match="finished episode .world 0.: call reset"):
        batch.check_running()  # no episode before the first reset
    batch.reset(seed=0)
    batch.check_running()
    batch.step(np.zeros((2, 2, 2)))
    assert batch.running.tolist() == [True, True]
    batch.end_episode(np.array([False, True]))
    assert batch.running.tolist() == [True, False]
    batch.reset(mask=np.array([False, True]))
    batch.step(np.zeros((2, 2, 2)))  # world 0 reaches its 2 steps, world 1 has one left
    assert batch.running.tolist() == [False, True]


def test_oracle_observation_is_consistent():
    """Fields agree with each other and with eq. (12): flow = H u_f + G d."""
    env = omniform_env.make("random_leader")
    obs, _ = env.reset(seed=3)
    pol = FeedbackLinearizationPolicy(env)
    for _ in range(5):
        obs, *_ = env.step(pol(obs))
    o = obs["follower_1"].astype(float)
    f = SUMMARY_FIELDS
    H, G = interaction_matrices(o[f["pixel"]], -1.0)
    assert np.allclose(o[f["error"]], o[f["pixel"]] - o[f["desired"]], atol=1e-6)
    assert np.allclose(o[f["flow"]], H @ o[f["own_motion"]] + o[f["leader_term"]], atol=1e-5)
    assert o[f["valid"]][0] == 1.0
    desired = [np.sqrt(0.5) * np.cos(-np.pi / 6), np.sqrt(0.5) * np.sin(-np.pi / 6)]
    assert np.allclose(o[f["desired"]], desired, atol=1e-6)


def test_oracle_flow_matches_pixel_finite_difference():
    """With constant inputs, the observed flow is the derivative of the observed pixel."""
    env = omniform_env.make("v_formation", dt=0.001, duration=1.0)
    obs, _ = env.reset(seed=0)
    act = {a: np.array([0.3, -0.2], np.float32) for a in env.agents}
    o1, *_ = env.step(act)
    o2, *_ = env.step(act)
    o3, *_ = env.step(act)
    fd = (o3["follower_0"][:2].astype(float) - o1["follower_0"][:2]) / 0.002
    assert np.allclose(o2["follower_0"][2:4], fd, atol=2e-3)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise_and_leave_state(bad):
    env = omniform_env.make("v_formation")
    env.reset(seed=0)
    before = env.world.poses.copy()
    with pytest.raises(ValueError, match="follower_1.*not finite"):
        env.step({"follower_0": np.zeros(2), "follower_1": np.array([bad, 0.0])})
    assert np.array_equal(env.world.poses, before) and env.world.time[0] == 0.0


@pytest.mark.parametrize("action", [np.array([0.0, np.nan], np.float32), [np.inf, 0.0], (0.0, -np.inf),
                                    np.array([np.nan, 0.0, 1.0, 2.0])[::2]])  # a strided view
def test_non_finite_actions_of_any_type_raise_naming_the_agent_and_value(action):
    """float32 arrays, lists and tuples take the same checks as float64 arrays."""
    env = omniform_env.make("random_leader")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"follower_0.*not finite: \[.*(nan|inf)"):
        env.step({"follower_0": action, "follower_1": np.zeros(2)})
    with pytest.raises(ValueError, match="action of follower_1"):
        env.step({"follower_0": np.zeros(2), "follower_1": np.array([True, False])})   # bools are not actions


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_step_dicts_and_infos_are_fresh_and_follow_the_batch(backend, monkeypatch):
    """The parallel env's dicts hold the batch's rows, in agent order also once a follower ended."""
    monkeypatch.setenv("OMNIFORM_ENV_BACKEND", backend)
    env = omniform_env.make("random_leader", termination={"lost": True, "collision": False})
    obs, infos = env.reset(seed=3)
    assert env.world.backend.name == backend
    seen, ended_once = [], False
    act = {"follower_0": np.array([1.0, 1.0], np.float32), "follower_1": np.array([0.2, -0.1])}
    while env.agents:
        obs, rew, term, trunc, infos = env.step({a: act[a] for a in env.agents})
        records = env.batch.infos()
        for a in obs:
            i = env._index[a]
            want = {k: v for k, v in records[i].items() if k != "termination_reason"}
            want["termination_code"] = int(env.world.reason[0, i])
            assert list(infos[a]) == list(want)                            # the keys in the same order
            for k, v in want.items():
                np.testing.assert_array_equal(infos[a][k], v, err_msg=k)
            assert type(infos[a]["termination_code"]) is int and type(infos[a]["image_error"]) is float
        ended_once |= any(term.values())
        assert all(infos[a] is not r for a in infos for r in seen)          # fresh dicts on every call
        seen = list(infos.values())
    assert ended_once                                                         # the partial branch ran


def test_bad_action_dicts_raise():
    env = omniform_env.make("v_formation")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="no action for live agent 'follower_1'"):
        env.step({"follower_0": np.zeros(2)})
    with pytest.raises(ValueError, match="unknown agent 'follower_9'"):
        env.step({"follower_0": np.zeros(2), "follower_1": np.zeros(2), "follower_9": np.zeros(2)})
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step({"follower_0": np.zeros(3), "follower_1": np.zeros(2)})


def test_actuator_limits_clip_and_unsaturated_scales():
    env = omniform_env.make("random_leader")
    env.reset(seed=0)
    _, _, _, _, infos = env.step({"follower_0": np.array([5.0, -5.0]), "follower_1": np.array([0.5, 0.2])})
    assert np.allclose(infos["follower_0"]["command"], [1.5, -1.5])
    assert np.allclose(infos["follower_1"]["command"], [0.75, 0.3])
    env = omniform_env.make("v_formation")  # limits: false, scale 2
    env.reset(seed=0)
    _, _, _, _, infos = env.step({"follower_0": np.array([3.0, 0.0]), "follower_1": np.zeros(2)})
    assert np.allclose(infos["follower_0"]["command"], [6.0, 0.0])


def test_follower_terminates_when_leader_leaves_the_image():
    env = omniform_env.make("v_formation")
    env.reset(seed=0)
    reason, steps = None, 0
    while env.agents and steps < 2000:
        # follower_0 drives backwards, away from the leader; follower_1 keeps station roughly
        _, rewards, term, trunc, infos = env.step({a: np.array([-1.0, 0.0]) if a == "follower_0" else np.zeros(2)
                                                   for a in env.agents})
        steps += 1
        if term.get("follower_0"):
            reason = env.termination_reason(infos["follower_0"]["termination_code"])
            assert rewards["follower_0"] < -env.scenario.termination_penalty + 1e-9
            break
    assert reason == "lost_horizon"
    assert "follower_0" not in env.agents
    # its robot stands still from now on
    pose = env.world.poses[0, env.world.follower_index[0]].copy()
    env.step({a: np.zeros(2) for a in env.agents})
    assert np.array_equal(env.world.poses[0, env.world.follower_index[0]], pose)


def test_collision_terminates():
    followers = [{"follows": "leader_0", "r_d": 0.5, "alpha_d_deg": 0.0, "init": {"offset": [-1.0, 0.0, 0.0]}},
                 {"follows": "leader_0", "r_d": 0.5, "alpha_d_deg": 30.0}]
    env = omniform_env.make("random_leader", followers=followers, init_noise={"xy": 0.0, "theta": 0.0})
    env.reset(seed=0)
    for _ in range(100):  # follower_0 drives straight into the leader, 1 ahead, at full speed
        _, _, term, _, infos = env.step({a: np.array([1.0, 0.0]) if a == "follower_0" else np.zeros(2)
                                         for a in env.agents})
        if term.get("follower_0"):
            break
    assert env.termination_reasons[infos["follower_0"]["termination_code"]] == "collision"
    assert "follower_0" not in env.agents and "follower_1" in env.agents


def test_truncation_at_duration():
    env = omniform_env.make("v_formation", duration=1.0)
    obs, _ = env.reset(seed=0)
    pol = FeedbackLinearizationPolicy(env)
    n = 0
    while env.agents:
        obs, _, term, trunc, infos = env.step(pol(obs))
        n += 1
    assert n == 20 and all(trunc.values()) and not any(term.values())
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


@pytest.mark.parametrize("scenario", ["random_leader", "wedge"])
def test_batch_matches_parallel_env(scenario):
    """The ParallelEnv is a view of a batch of one: world i of a batch of 8 seeded s is the env seeded s + i.

    Over two episodes (the second from each world's own generator after a masked reset), step by
    step: observations, rewards, terminations and poses, with the reference policy.
    """
    W, s = 8, 5
    batch = FormationBatch(scenario, num_worlds=W, duration=6.0)
    policy = FeedbackLinearizationPolicy(batch)
    envs = [omniform_env.make(scenario, duration=6.0) for _ in range(W)]
    env_obs = [env.reset(seed=s + i)[0] for i, env in enumerate(envs)]
    obs_b = batch.reset(seed=s)
    for episode in range(2):
        for t in range(batch.scenario.num_steps):
            for i, env in enumerate(envs):  # followers that terminated drop out of the env's dicts
                for a, o in env_obs[i].items():
                    assert np.array_equal(obs_b[i, env._index[a]], o), (episode, t, i, a)
                np.testing.assert_array_equal(batch.world.poses[i], env.world.poses[0])
            actions = policy.act(obs_b)
            obs_b, rew, ended, trunc = batch.step(actions)
            for i, env in enumerate(envs):
                live = list(env.agents)
                if not live:  # every follower of this world has terminated; the batch world runs on, standing
                    continue
                env_obs[i], env_rew, env_term, _, _ = env.step({a: actions[i, env._index[a]] for a in live})
                env_obs[i] = {a: o for a, o in env_obs[i].items() if a in env.agents}
                for a in live:  # rewards: the same formula on arrays of another shape (SIMD sums: ~1 ulp)
                    assert rew[i, env._index[a]] == pytest.approx(env_rew[a], rel=1e-12, abs=1e-15)
                    assert ended[i, env._index[a]] == env_term[a]
        assert trunc.all()

        if episode == 0:  # the next episode: worlds 0, 3 and 5 first (masked), then the rest
            first = np.isin(np.arange(W), [0, 3, 5])
            batch.reset(mask=first)
            obs_b = batch.reset(mask=~first)
            env_obs = [env.reset()[0] for env in envs]
    # the worlds differ (random schedules and initial poses) and stay finite
    assert np.isfinite(obs_b).all() and not np.allclose(obs_b[0], obs_b[1])


def test_world_i_of_any_batch_size_is_the_same():
    """Batches of 1, 3 and 8 seeded s + offsets agree world by world (the documented s + i rule)."""
    runs = {}
    for W in (1, 3, 8):
        batch = FormationBatch("random_leader", W)
        runs[W] = [batch.reset(seed=10)]
        for _ in range(30):
            runs[W].append(batch.step(np.full((W, 2, 2), 0.2))[0])
        runs[W] = np.stack(runs[W])  # (T, W, F, D)
    np.testing.assert_array_equal(runs[1][:, 0], runs[3][:, 0])
    np.testing.assert_array_equal(runs[3], runs[8][:, :3])
    assert [r.rng is r.world_rngs[0] for r in (FormationBatch("v_formation", 1),)] == [True]


def test_rgb_render():
    pytest.importorskip("matplotlib")
    env = omniform_env.make("wedge", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 1.0
    assert omniform_env.make("wedge").render() is None
    env.close()


def test_human_render_headless(monkeypatch):
    """The human mode shows, in a (dummy) pygame window, the same frame rgb_array returns; close() closes it."""
    pygame = pytest.importorskip("pygame")
    pytest.importorskip("matplotlib")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = omniform_env.make("v_formation", render_mode="human", duration=0.1)
    assert env.metadata["render_fps"] == 20  # 1 / dt
    env.reset(seed=0)
    assert env.render() is None  # human mode draws into the window, returns nothing
    env.step({a: np.zeros(2) for a in env.agents})  # each step redraws the window
    screen = pygame.display.get_surface()
    shown = pygame.surfarray.array3d(screen).swapaxes(0, 1)
    twin = omniform_env.make("v_formation", render_mode="rgb_array", duration=0.1)
    twin.reset(seed=0)
    twin.step({a: np.zeros(2) for a in twin.agents})
    frame = twin.render()
    assert shown.shape == frame.shape == (640, 960, 3)
    np.testing.assert_array_equal(shown, frame)
    assert frame.std() > 1.0
    env.close()
    assert not pygame.display.get_init() and env._renderer is None


@pytest.mark.parametrize("obs_mode", ["features", "segmented"])
def test_batch_matches_parallel_env_in_vision_modes(obs_mode):
    # world i of a batch seeded s = a batch of one seeded s + i, over 12 steps (warm-started consensus included)
    W, s, T = 3, 5, 12
    batch = FormationBatch("random_leader", W, obs_mode)
    obs_b = [batch.reset(seed=s)]
    for _ in range(T):
        obs_b.append(batch.step(np.zeros((W, 2, 2)))[0])
    for i in range(W):
        env = FormationBatch("random_leader", 1, obs_mode)
        obs = [env.reset(seed=s + i)]
        for _ in range(T):
            obs.append(env.step(np.zeros((1, 2, 2)))[0])
        np.testing.assert_array_equal(np.stack(obs)[:, 0], np.stack(obs_b)[:, i])


def test_state_is_the_global_ground_truth_by_index():
    """state(): robot j at [7 j, 7 j + 7) = X, Y, cos, sin, v, omega, alive; progress t / duration last."""
    from omniform_env.env.batch import STATE_ROBOT_LAYOUT, state_size

    env = omniform_env.make("wedge", duration=1.0)
    N = env.world.num_robots
    assert env.state_space.shape == (7 * N + 1,) == (state_size(N),) and env.state_space.dtype == np.float32
    assert sum(size for _, size, _, _ in STATE_ROBOT_LAYOUT) == 7
    env.reset(seed=3)
    s0 = env.state()
    assert env.state_space.contains(s0) and s0[-1] == 0.0
    env.step({a: np.array([0.2, -0.1]) if a == "follower_0" else np.zeros(2) for a in env.agents})
    s = env.state().reshape(-1)
    robots, progress = s[:-1].reshape(N, 7), s[-1]
    poses, inputs = env.world.poses[0], env.world.inputs[0]
    np.testing.assert_allclose(robots[:, :2], poses[:, :2], rtol=1e-6)
    np.testing.assert_allclose(robots[:, 2], np.cos(poses[:, 2]), atol=1e-6)
    np.testing.assert_allclose(robots[:, 3], np.sin(poses[:, 2]), atol=1e-6)
    np.testing.assert_allclose(robots[:, 4:6], inputs, atol=1e-6)
    L = env.world.num_leaders
    np.testing.assert_allclose(robots[L, 4:6], [0.2 * 1.5, -0.1 * 1.5], atol=1e-6)  # follower_0's command
    assert robots[:, 6].tolist() == [1.0] * N and progress == pytest.approx(1 / env.scenario.num_steps)
    # a terminated follower's alive entry drops to 0
    env.batch.world.alive[0, 1] = False
    assert env.state()[7 * (L + 1) + 6] == 0.0
    # the batch gives every world's state
    batch = FormationBatch("wedge", 3)
    batch.reset(seed=3)
    assert batch.state().shape == (3, 7 * N + 1)
    np.testing.assert_array_equal(batch.state()[0], s0)


def test_render_fps_comes_from_dt():
    from omniform_env.rl.views import CentralisedFormationEnv

    assert omniform_env.make("random_leader").metadata["render_fps"] == 10  # dt = 0.1
    assert omniform_env.make("v_formation").metadata["render_fps"] == 20  # dt = 0.05
    assert omniform_env.make("v_formation", dt=0.04, duration=1.0).metadata["render_fps"] == 25
    assert omniform_env.make("v_formation", dt=0.03, duration=0.99).metadata["render_fps"] == pytest.approx(1 / 0.03)
    assert CentralisedFormationEnv("random_leader", dt=0.2).metadata["render_fps"] == 5
    assert FormationEnv.metadata["render_fps"] == 20  # the class default, before a scenario is loaded


@pytest.mark.parametrize("scenario", ["random_leader", "v_formation"])
def test_leader_inputs_incremental_segment_equals_a_full_search(scenario):
    # the schedule's segment is found from the previous call's; it must equal the full search, across resets
    dt = load_scenario(scenario).dt  # an episode longer than the 2400 steps (a truncated world is not stepped)
    b = FormationBatch(scenario, 16, "oracle", termination={"lost": False, "collision": False}, duration=2500 * dt)
    b.reset(seed=4)
    w = b.world
    actions = np.zeros((16, w.num_followers, 2))
    for k in range(2400):
        seg = np.maximum(np.sum(w.seg_start <= w.time[:, None, None] + 1e-9, axis=-1) - 1, 0)
        full = np.take_along_axis(w.seg_input, seg[..., None, None], axis=2)[:, :, 0]
        np.testing.assert_array_equal(w.leader_inputs(), full)
        b.step(actions)
        if k % 500 == 499:
            b.reset(mask=np.arange(16) % 3 == 0)


@pytest.mark.parametrize("mode, options", [("oracle", {}), ("features", {}), ("features", {"backend": "numpy"}),
                                           ("segmented", {}), ("image", {})])
def test_reset_into_the_latest_observation_gives_the_new_observation(monkeypatch, mode, options):
    """``reset(mask, out=obs)`` updates the last step's observation in place to what ``reset(mask)`` returns."""
    if options.get("backend"):
        monkeypatch.setenv("OMNIFORM_ENV_BACKEND", options["backend"])
    kept, into = FormationBatch("random_leader", 4, mode), FormationBatch("random_leader", 4, mode)
    kept.reset(seed=0), into.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(9):
        actions = rng.uniform(-1.0, 1.0, (4, 2, 2))
        a, b = kept.step(actions)[0], into.step(actions)[0]
        if t % 3 == 1:
            mask = np.array([t % 2 == 0, True, False, False])
            a, b2 = kept.reset(mask=mask), into.reset(mask=mask, out=b)
            assert b2 is b
        for key in (a if isinstance(a, dict) else [None]):
            np.testing.assert_array_equal(a if key is None else a[key], b if key is None else b[key])


def test_reset_into_a_wrong_array_names_it_and_changes_nothing():
    b = FormationBatch("random_leader", 3, "features")
    obs = b.reset(seed=0)
    steps = b.world.step_count.copy()
    b.step(np.zeros((3, 2, 2)))
    for bad in (obs[:2], obs.astype(np.float64), obs.tolist()):
        with pytest.raises(ValueError, match="out must be this batch's latest observation"):
            b.reset(mask=np.array([True, False, False]), out=bad)
    assert np.array_equal(b.world.step_count, steps + 1)              # no world was reset
