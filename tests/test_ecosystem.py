"""The ecosystem's conventions: typed infos, Gymnasium's vector entry point, PettingZoo's AEC ids and task modules."""

import gymnasium
import numpy as np
import pettingzoo
import pytest
from gymnasium.vector import AutoresetMode
from pettingzoo.test import api_test

import omniform_env
from omniform_env.env.parallel import TERMINATION_NAMES
from omniform_env.env.registration import task_ids
from omniform_env.rl.vector import FormationVectorEnv

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

ID = "omniform_env/RandomLeader-v0"


def _numbers_only(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) or (
        isinstance(value, np.ndarray) and value.dtype.kind in "iuf")


def test_infos_hold_numbers_only_and_the_reason_names_stay_available():
    env = omniform_env.make("v_formation")
    _, infos = env.reset(seed=0)
    for _ in range(400):
        if not env.agents:
            break
        # follower_0 backs away from the leader until it loses it
        _, _, term, _, infos = env.step({a: np.array([-1.0, 0.0]) if a == "follower_0" else np.zeros(2)
                                         for a in env.agents})
        assert all(_numbers_only(v) for info in infos.values() for v in info.values()), infos
        if term.get("follower_0"):
            break
    code = infos["follower_0"]["termination_code"]
    assert code > 0 and env.termination_reasons[code] == env.termination_reason(code) == "lost_horizon"
    assert infos["follower_1"]["termination_code"] == 0 and env.termination_reason(0) is None
    assert TERMINATION_NAMES[0] == "" and "collision" in TERMINATION_NAMES
    for bad in (-1, len(TERMINATION_NAMES), "1", True):
        with pytest.raises(ValueError, match="unknown termination_code"):
            env.termination_reason(bad)


@pytest.mark.parametrize("view", ["centralised", "single_follower"])
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_entry_point_matches_sync_vector_env_step_for_step(view, mode):
    batched = gymnasium.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point", view=view,
                                 autoreset_mode=mode.value)
    sync = gymnasium.make_vec(ID, num_envs=3, vectorization_mode="sync", view=view,
                              vector_kwargs={"autoreset_mode": mode})
    assert isinstance(batched.unwrapped, FormationVectorEnv) and batched.metadata["autoreset_mode"] == mode
    assert batched.single_observation_space == sync.single_observation_space
    assert batched.action_space == sync.action_space
    a, _ = batched.reset(seed=3)
    b, _ = sync.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    rng, ends = np.random.default_rng(0), 0
    for _ in range(600):  # random actions: several episodes end early in every sub-environment
        action = rng.uniform(-1, 1, batched.action_space.shape).astype(np.float32)
        out, ref = batched.step(action), sync.step(action)
        for x, y in zip(out[:4], ref[:4]):
            np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)
        assert batched.observation_space.contains(out[0])
        if mode == AutoresetMode.SAME_STEP and out[4].get("_final_obs", np.zeros(3, bool)).any():
            i = int(np.flatnonzero(out[4]["_final_obs"])[0])
            np.testing.assert_allclose(out[4]["final_obs"][i], ref[4]["final_obs"][i], rtol=1e-6)
        ends += int(np.sum(out[2] | out[3]))
    assert ends >= 3
    assert set(out[4]) >= {"image_error", "termination_codes", "_image_error"}


def test_vector_env_refuses_bad_arguments_naming_them():
    with pytest.raises(ValueError, match="autoreset_mode must be one of NextStep, SameStep"):
        FormationVectorEnv("random_leader", 2, autoreset_mode="Disabled")
    with pytest.raises(ValueError, match="unknown view 'joint'"):
        FormationVectorEnv("random_leader", 2, view="joint")
    with pytest.raises(ValueError, match="num_envs"):
        FormationVectorEnv("random_leader", 0)
    with pytest.raises(ValueError, match="learner"):
        FormationVectorEnv("random_leader", 2, view="single_follower", learner=5)
    env = FormationVectorEnv("random_leader", 2)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros((2, 4)))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        env.step(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="scenario"):
        gymnasium.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", scenario="column")


@pytest.mark.parametrize("task", task_ids())
def test_aec_ids_pass_the_pettingzoo_api_test(task):
    env = pettingzoo.make("aec", task)
    api_test(env, num_cycles=30)


def test_task_modules_offer_env_parallel_env_and_raw_env():
    from omniform_env.env.tasks import TASK_MODULES, random_leader_v0

    assert sorted(TASK_MODULES) == ["column_v0", "random_leader_v0", "v_formation_v0", "wedge_v0"]
    par = random_leader_v0.parallel_env(obs_mode="segmented")
    assert par.obs_mode == "segmented" and par.scenario.name == "random_leader"
    api_test(random_leader_v0.env(), num_cycles=10)
    api_test(random_leader_v0.raw_env(), num_cycles=10)
    import omniform_env.env.tasks.wedge_v0 as wedge

    assert wedge.parallel_env().scenario.name == "wedge"


def test_module_prefixed_id_imports_the_package():
    env = gymnasium.make(f"omniform_env:{ID}", view="single_follower")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (15,)


def test_benchmark_takes_the_newest_simple_spread_that_mpe2_has(tmp_path, monkeypatch):
    import importlib.machinery
    import importlib.util

    from omniform_env.cli import benchmark

    package = tmp_path / "mpe2"
    package.mkdir()
    spec = importlib.machinery.ModuleSpec("mpe2", None, is_package=True)
    spec.submodule_search_locations = [str(package)]
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: spec if name == "mpe2" else real(name, *a))
    (package / "simple_spread_v3.py").write_text("")
    assert benchmark.mpe2_spread_name() == "simple_spread_v3"        # mpe2 1.1
    (package / "simple_spread_v4.py").write_text("")
    assert benchmark.mpe2_spread_name() == "simple_spread_v4"        # mpe2 1.2 and later
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "mpe2" else real(name, *a))
    assert benchmark.mpe2_spread_name() == "simple_spread_v4"        # not installed: the newest name


def test_benchmark_builds_the_installed_mpe2_peer():
    mpe2 = pytest.importorskip("mpe2")
    from omniform_env.cli import benchmark

    module = __import__(f"mpe2.{benchmark.MPE2_ENV}", fromlist=["parallel_env"])
    assert module.parallel_env(continuous_actions=True, max_cycles=5).possible_agents
    assert benchmark.MPE2_ENV.startswith("simple_spread_v") and mpe2.__name__ == "mpe2"


@pytest.mark.slow
def test_train_ppo_images_script_takes_total_timesteps(tmp_path):
    pytest.importorskip("stable_baselines3")
    from baseline_scripts import load_baseline

    result = load_baseline("train_ppo_images").main(["--total-timesteps", "64", "--eval-seeds", "1",
                                                      "--image-size", "36", "--out", str(tmp_path)])
    assert result["timesteps"] == 64 and (tmp_path / "results.json").is_file()


def test_train_ppo_images_old_timesteps_flag_is_a_deprecated_alias(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    from baseline_scripts import load_baseline

    script = load_baseline("train_ppo_images")

    class Stop(Exception):
        pass

    def make(task, **kwargs):  # stop before training: the flags have been read
        raise Stop

    monkeypatch.setattr(script.gymnasium, "make", make)
    with pytest.warns(FutureWarning, match="--timesteps is deprecated: use --total-timesteps"), pytest.raises(Stop):
        script.main(["--timesteps", "77", "--out", str(tmp_path)])


ZOO_KEYS = {"env_kwargs", "n_envs", "n_timesteps", "policy", "normalize", "policy_kwargs"}  # rl_zoo3's own keys


def _zoo_file(name):
    import yaml

    from omniform_env.sim.scenario import CONFIG_DIR

    return yaml.safe_load((CONFIG_DIR / "rl_zoo3" / name).read_text())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ppo_centralised.yml", "ppo_single_follower.yml"])
def test_rl_zoo3_hyperparameters_build_the_tuned_ppo(name):
    """What rl_zoo3's ExperimentManager does with an entry: env_kwargs to the env, the rest to PPO."""
    sb3 = pytest.importorskip("stable_baselines3")
    import inspect

    import torch.nn as nn
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    hyper = _zoo_file(name)
    assert set(hyper) <= {f"omniform_env/{t}" for t in omniform_env.env.registration.TASKS}
    ppo_keys = set(inspect.signature(sb3.PPO.__init__).parameters)
    for env_id, entry in hyper.items():
        assert set(entry) - ZOO_KEYS <= ppo_keys, set(entry) - ZOO_KEYS - ppo_keys
        kwargs = {k: v for k, v in entry.items() if k not in ZOO_KEYS}
        schedule, start = kwargs.pop("learning_rate").split("_")
        assert schedule == "lin"
        venv = VecNormalize(make_vec_env(env_id, n_envs=2, env_kwargs=entry["env_kwargs"]), gamma=entry["gamma"],
                            **eval(entry["normalize"]))
        assert venv.get_attr("scenario")[0].precision_bonus == 1.0
        view = venv.get_attr("spec")[0].kwargs
        assert view["task_id"] == env_id.split("/")[1]
        kwargs.update(n_steps=8, batch_size=16)                # a tiny budget, the same keys
        rate = float(start)
        model = sb3.PPO(entry["policy"], venv, learning_rate=lambda p, rate=rate: p * rate, device="cpu",
                        policy_kwargs=eval(entry["policy_kwargs"], {"nn": nn}), **kwargs)
        model.learn(16)
        assert model.policy.action_net.out_features == venv.action_space.shape[0]


def test_torchrl_routes_without_torchrl_name_the_extra(monkeypatch):
    import sys

    from omniform_env.env.torchrl import make_torchrl_env
    from omniform_env.extras import MissingExtra
    from omniform_env.rl import torchrl_marl

    folder = torchrl_marl.SHIPPED / "mappo_random_leader"
    assert torchrl_marl.is_marl_checkpoint(folder)               # found without torch
    monkeypatch.setitem(sys.modules, "torchrl", None)
    with pytest.raises(MissingExtra, match=r"omniform_env\[torchrl\]"):
        torchrl_marl.load_marl_checkpoint(folder)
    with pytest.raises(MissingExtra, match=r"omniform_env\[torchrl\]"):
        make_torchrl_env("random_leader", 2)
