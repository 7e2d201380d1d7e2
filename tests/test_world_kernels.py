"""The compiled world step (omniform_env.sim.kernels) and oracle observation (omniform_env.env.kernels)
against the NumPy path, bit for bit, and the world's cache of heading cosines."""

import copy

import numpy as np
import pytest

from omniform_env.backend import BACKEND_VARIABLE
from omniform_env.env.batch import INFO_KEYS
from omniform_env.env.modes import OracleObservation
from omniform_env.sim.scenario import load_scenario
from omniform_env.sim.world import FormationWorld

pytest.importorskip("numba")


def _scenario(name, **changes):
    sc = load_scenario(name)
    data = copy.deepcopy(sc.raw)
    data.update(changes)
    return load_scenario(data)


SCENARIOS = {
    "v_formation": lambda: _scenario("v_formation", termination={"lost": False, "collision": False}),
    "random_leader_terminating": lambda: _scenario("random_leader", termination={"lost": True, "collision": True}),
    "column_substeps": lambda: _scenario("column", substeps=3),
    "wedge": lambda: _scenario("wedge"),
}


def _commands(rng, t, W, F):
    """Random commands with exact zeros (the series branch), tiny turn rates and large ones."""
    u = rng.uniform(-2.0, 2.0, (W, F, 2))
    u[0, :, 1] = 3.0                                     # world 0 turns on the spot: its headings wrap
    if t % 7 == 0:
        u[..., 1] = 0.0
    elif t % 7 == 1:
        u[..., 1] = rng.choice([1e-12, -3e-10, 5e-9], (W, F))
    return u


@pytest.mark.parametrize("name", SCENARIOS)
def test_compiled_world_step_is_the_numpy_step_bit_for_bit(name):
    sc = SCENARIOS[name]()
    W = 6
    ref, fast = FormationWorld(sc, W, backend="numpy"), FormationWorld(sc, W, backend="numba")
    assert (ref.backend.name, fast.backend.name) == ("numpy", "numba")
    obs_ref, obs_fast = OracleObservation(ref), OracleObservation(fast)
    rng = np.random.default_rng(3)
    for world in (ref, fast):
        world.reset([np.random.default_rng(100 + i) for i in range(W)])
    ended, wraps = 0, 0
    for t in range(160):
        u = _commands(rng, t, W, ref.num_followers)
        before = ref.poses[..., 2].copy()
        ref.step(u)
        fast.step(u)
        wraps += int(np.sum(np.abs(ref.poses[..., 2] - before) > np.pi))
        new_ref, new_fast = ref.update_terminations(), fast.update_terminations()
        ended += int(new_ref.sum())
        np.testing.assert_array_equal(new_ref, new_fast)
        for attr in ("poses", "inputs", "time", "alive", "reason"):
            np.testing.assert_array_equal(getattr(ref, attr), getattr(fast, attr), err_msg=attr)
        np.testing.assert_array_equal(ref.followed_position(), fast.followed_position())
        np.testing.assert_array_equal(ref.followed_pixel(), fast.followed_pixel())
        np.testing.assert_array_equal(ref.external_input(), fast.external_input())
        np.testing.assert_array_equal(ref.world_error(), fast.world_error())
        np.testing.assert_array_equal(obs_ref.observe(), obs_fast.observe())
        if t % 25 == 24:                                              # the schedule read at an earlier time, and now
            for when in (0.5 * ref.time, None):
                np.testing.assert_array_equal(ref.leader_inputs(when), fast.leader_inputs(when))
        if t % 40 == 39:                                              # a partial reset, different worlds each time
            mask = rng.random(W) < 0.5
            for world in (ref, fast):
                world.reset([np.random.default_rng(200 + t + i) for i in range(W)], mask)
    assert wraps > 0                                               # headings went round: the wrap was exercised
    if name == "random_leader_terminating":
        assert ended > 0                                           # terminations compared, not only running worlds


def test_pose_trig_follows_writes_to_the_poses():
    sc = load_scenario("v_formation")
    world = FormationWorld(sc, 3, backend="numpy")
    world.reset(np.random.default_rng(0))
    c, s = world.pose_trig()
    np.testing.assert_array_equal(c, np.cos(world.poses[..., 2]))
    assert world.pose_trig()[0] is c                                # kept while the headings stay
    world.poses[1, 2, 2] += 0.5                                     # a caller moves a robot in place
    c2, s2 = world.pose_trig()
    np.testing.assert_array_equal(c2, np.cos(world.poses[..., 2]))
    np.testing.assert_array_equal(s2, np.sin(world.poses[..., 2]))
    assert c2[1, 2] != c[1, 2]
    with pytest.raises(ValueError):
        c2[0, 0] = 1.0                                              # read-only: shared with the sensor


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_pose_trig_is_taken_again_after_step_and_reset(backend):
    sc = load_scenario("random_leader")
    world = FormationWorld(sc, 2, backend=backend)
    world.reset([np.random.default_rng(1), np.random.default_rng(2)])
    c0, _ = world.pose_trig()
    world.step(np.full((2, world.num_followers, 2), 0.7))                   # every robot turns
    c1, s1 = world.pose_trig()
    assert c1 is not c0
    np.testing.assert_array_equal(c1, np.cos(world.poses[..., 2]))
    np.testing.assert_array_equal(s1, np.sin(world.poses[..., 2]))
    world.reset([np.random.default_rng(5), np.random.default_rng(6)])
    c2, s2 = world.pose_trig()
    np.testing.assert_array_equal(c2, np.cos(world.poses[..., 2]))
    np.testing.assert_array_equal(s2, np.sin(world.poses[..., 2]))
    np.testing.assert_array_equal(world.followed_pixel(), _numpy_view(world))   # what the cameras see, too


def _numpy_view(world):
    """The followed pixels of ``world``'s poses, computed afresh on the NumPy path."""
    ref = FormationWorld(world.scenario, world.num_worlds, backend="numpy")
    ref.poses = world.poses.copy()
    ref._refresh()
    return ref.followed_pixel()


@pytest.mark.parametrize("lost", [True, False])
def test_compiled_terminations_test_collisions_as_numpy_does(lost):
    """The compiled end of followers tests collisions itself: the NumPy collisions() and codes, bit for bit."""
    sc = _scenario("random_leader", termination={"lost": lost, "collision": True})
    W = 64
    ref, fast = FormationWorld(sc, W, backend="numpy"), FormationWorld(sc, W, backend="numba")
    for world in (ref, fast):
        world.reset([np.random.default_rng(7 + i) for i in range(W)])
    rng = np.random.default_rng(0)
    poses = ref.poses.copy()
    F, two_r = ref.num_followers, 2.0 * sc.robot_radius
    # followers moved next to another robot: inside, outside and exactly at the collision distance
    other = rng.integers(0, ref.num_robots, (W, F))
    gap = rng.choice([0.5 * two_r, two_r, np.nextafter(two_r, 0.0), 1.5 * two_r, 0.0], (W, F))
    for k in range(F):
        j = ref.follower_index[k]
        angle = rng.uniform(-np.pi, np.pi, W)
        poses[:, j, 0] = poses[np.arange(W), other[:, k], 0] + gap[:, k] * np.cos(angle)
        poses[:, j, 1] = poses[np.arange(W), other[:, k], 1] + gap[:, k] * np.sin(angle)
    for world in (ref, fast):
        world.poses = poses.copy()
        world._refresh()
    new_ref, new_fast = ref.update_terminations(), fast.update_terminations()
    np.testing.assert_array_equal(new_ref, new_fast)
    np.testing.assert_array_equal(ref.reason, fast.reason)
    np.testing.assert_array_equal(ref.alive, fast.alive)
    assert (ref.reason == 3).any() and (ref.reason != 3).any()     # some collided, some did not


def test_world_backend_follows_the_environment_variable(monkeypatch):
    sc = load_scenario("v_formation")
    monkeypatch.setenv(BACKEND_VARIABLE, "numpy")
    assert FormationWorld(sc, 1).backend.name == "numpy"
    monkeypatch.setenv(BACKEND_VARIABLE, "auto")
    assert FormationWorld(sc, 1).backend.name == "numba"
    with pytest.raises(ValueError, match="backend"):
        FormationWorld(sc, 1, backend="fortran")


@pytest.mark.parametrize("mode, sensor", [("oracle", {}), ("features", {}), ("segmented", {}),
                                          ("segmented", {"compiled_pipeline": 1})])
def test_environments_on_compiled_kernels_copy_and_pickle(mode, sensor, monkeypatch):
    """No module is kept on an object: the copies step on, the same as the original."""
    import pickle

    monkeypatch.setenv(BACKEND_VARIABLE, "numba")                    # whatever the run's default

    from omniform_env.env.parallel import FormationEnv

    data = copy.deepcopy(load_scenario("v_formation").raw)
    data["sensor"] = {**data.get("sensor", {}), **sensor}
    env = FormationEnv(data, obs_mode=mode)
    assert env.world.backend.name == "numba"
    env.reset(seed=4)
    actions = {a: np.array([0.3, -0.2], np.float32) for a in env.agents}
    env.step(actions)
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    for _ in range(3):
        want = env.step(actions)[0]
        for other in copies:
            got = other.step(actions)[0]
            for agent in want:
                np.testing.assert_array_equal(got[agent], want[agent])


def _info_record(records):
    """Infos as one comparable array: each value's type name and its bits (floats, arrays) or its text."""
    flat = []
    for record in records:
        for key, value in record.items():
            bits = np.asarray(value, dtype=np.float64).tobytes().hex() if not isinstance(value, str | None) else value
            flat.append(f"{key}:{type(value).__name__}:{np.shape(value)}:{bits}")
    return np.array(flat)


@pytest.mark.parametrize("reward", [{}, {"error_shape": "log"}, {"precision_bonus": 0.5}])
@pytest.mark.parametrize("limits", [True, False])
def test_compiled_actions_and_rewards_are_the_numpy_ones(monkeypatch, reward, limits):
    """Actions, rewards, truncations, the running flags, the poses and every info, step by step."""
    from omniform_env.env.batch import FormationBatch

    data = copy.deepcopy(load_scenario("random_leader").raw)
    data["termination"] = {"lost": True, "collision": True}
    data["reward"] = {**data.get("reward", {}), **reward}
    data["actuators"] = {**data["actuators"], "limits": limits}
    runs = {}
    for backend in ("numpy", "numba"):
        monkeypatch.setenv(BACKEND_VARIABLE, backend)
        batch = FormationBatch(data, 5, "oracle")
        assert batch.world.backend.name == backend
        rng = np.random.default_rng(11)
        out, n_ended = [batch.reset(seed=2)], 0
        for t in range(200):
            a = rng.uniform(-3.0, 3.0, (5, batch.num_followers, 2))           # beyond the bound with limits
            a[~batch.world.alive] = np.nan                                     # ended followers' actions are ignored
            obs, rew, ended, trunc = batch.step(a)
            out += [obs, rew, ended, batch.last_action, trunc, batch.running.copy(), batch.world.poses.copy()]
            n_ended += int(ended.sum())
            if t % 9 == 0:                                                     # the infos, every key and a subset
                for keys in (INFO_KEYS, ("termination_reason", "image_error"), ("pose", "time")):
                    out.append(_info_record(batch.infos(keys)))
            if not batch.running.all():
                out.append(batch.reset(mask=~batch.running))
        bad = rng.uniform(-1.0, 1.0, (5, batch.num_followers, 2))
        live = np.argwhere(batch.world.alive)[0]
        bad[live[0], live[1], 1] = np.inf
        with pytest.raises(ValueError) as error:
            batch.step(bad)
        runs[backend] = (out, str(error.value))
        assert n_ended > 0                                                  # terminations (and their penalty) met
    (ref, ref_error), (fast, fast_error) = runs["numpy"], runs["numba"]
    assert len(ref) == len(fast) and ref_error == fast_error and "not finite" in ref_error
    for x, y in zip(ref, fast):
        np.testing.assert_array_equal(x, y)
