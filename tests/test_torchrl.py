"""TorchRL: PettingZooWrapper over the env, the batched FormationTorchEnv, MAPPO/IPPO checkpoints in compare."""

import json

import numpy as np
import pytest

torchrl = pytest.importorskip("torchrl")
import torch  # noqa: E402
from baseline_scripts import load_baseline  # noqa: E402
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import omniform_env  # noqa: E402
from omniform_env.cli import compare as compare_cli  # noqa: E402
from omniform_env.env.registration import TASKS  # noqa: E402
from omniform_env.env.torchrl import make_torchrl_env  # noqa: E402
from omniform_env.evaluation import evaluate  # noqa: E402
from omniform_env.rl import torchrl_marl  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::FutureWarning", "ignore::DeprecationWarning")


@pytest.mark.parametrize("scenario", sorted(TASKS.values()))
def test_pettingzoo_wrapper_checks_every_scenario_with_the_state(scenario):
    env = PettingZooWrapper(omniform_env.make(scenario), return_state=True)
    check_env_specs(env)
    td = env.rollout(4)
    F = len(omniform_env.make(scenario).possible_agents)
    assert td["follower", "observation"].shape == (4, F, 15)
    assert td["state"].shape[-1] == 7 * (F + 1) + 1
    assert (td["next", "follower", "info", "termination_code"] == 0).all()  # numbers TorchRL types (as float)


@pytest.mark.slow
@pytest.mark.parametrize("obs_mode", ["features", "segmented", "image", "image_segmented"])
def test_pettingzoo_wrapper_checks_the_vision_modes(obs_mode):
    env = PettingZooWrapper(omniform_env.make("random_leader", obs_mode=obs_mode), return_state=True)
    check_env_specs(env)
    assert env.rollout(2)["next", "follower", "reward"].shape == (2, 2, 1)


def test_batched_env_passes_check_env_specs_and_is_seeded_per_world():
    env = make_torchrl_env("random_leader", num_worlds=3)
    check_env_specs(env)
    env.set_seed(5)
    a = env.rollout(30, break_when_any_done=False)
    assert a["agents", "observation"].shape == (3, 30, 2, 15) and a["state"].shape == (3, 30, 22)
    env.set_seed(5)
    assert torch.equal(env.rollout(30, break_when_any_done=False)["state"][:, 0], a["state"][:, 0])
    # world i of a batch seeded s starts as the PettingZoo env seeded s + i
    pz = omniform_env.make("random_leader")
    pz.reset(seed=6)
    np.testing.assert_allclose(a["state"][1, 0].numpy(), pz.state())


def test_batched_env_ends_a_world_at_the_first_termination_and_resets_it():
    env = make_torchrl_env("random_leader", num_worlds=2)
    env.set_seed(0)
    td = env.reset()
    action = torch.zeros(2, 2, 2)
    action[0, 0, 0] = -1.0  # world 0, follower 0 drives backwards: it loses the leader
    for _ in range(200):
        td["agents", "action"] = action
        td, nxt = env.step_and_maybe_reset(td)
        if td["next", "done"][0]:
            break
    assert td["next", "terminated"][0] and td["next", "agents", "terminated"][0, 0]
    assert td["next", "agents", "truncated"][0, 1] and not td["next", "agents", "terminated"][0, 1]
    assert not td["next", "done"][1] and td["next", "agents", "reward"][0, 0] < -50
    assert nxt["state"][0, -1] == 0.0 and nxt["state"][1, -1] > 0.0  # world 0 restarted, world 1 runs on


def test_batched_env_refuses_image_observations_naming_the_mode():
    with pytest.raises(ValueError, match="obs_mode 'image'"):
        make_torchrl_env("random_leader", num_worlds=2, obs_mode="image")
    with pytest.raises(ValueError, match="num_worlds"):
        make_torchrl_env("random_leader", num_worlds=0)


def test_marl_config_names_bad_keys_and_values():
    with pytest.raises(ValueError, match="unknown MARL config key 'lr'"):
        torchrl_marl.check_marl_config({"lr": 1.0})
    with pytest.raises(ValueError, match="algorithm must be one of mappo, ippo"):
        torchrl_marl.check_marl_config({"algorithm": "qmix"})
    with pytest.raises(ValueError, match="hidden"):
        torchrl_marl.check_marl_config({"hidden": [0]})
    with pytest.raises(ValueError, match="unknown MARL recipe 'nope'"):
        torchrl_marl.load_marl_config("nope")
    assert torchrl_marl.load_marl_config("random_leader")["algorithm"] == "mappo"


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_train_marl_script_saves_plain_data_that_compare_runs(tmp_path, algorithm, capsys):
    out = tmp_path / algorithm
    load_baseline("train_marl").main(["--algorithm", algorithm, "--out", str(out), "--total-timesteps", "2048",
                                      "--num-worlds", "8", "--eval-freq", "1024"])
    for name in ("best", "final"):
        assert torchrl_marl.is_marl_checkpoint(out / name)
        weights = torch.load(out / name / "policy.pt", weights_only=True)
        assert all(isinstance(v, torch.Tensor) for v in weights.values())
    meta = json.loads((out / "final" / "marl.json").read_text())
    assert meta["config"]["algorithm"] == algorithm and meta["record"]["agents"] == ["follower_0", "follower_1"]
    assert meta["config"]["total_timesteps"] == 2048
    assert len(meta["record"]["curve"]) == 2  # 8 worlds x 64 steps x 2 followers = 1024 per rollout
    ck = torchrl_marl.load_marl_checkpoint(out / "final")
    env = omniform_env.make("random_leader")
    results, _ = evaluate(env, ck.policy(env), [0])
    assert results["summary"]["episodes"] == 1
    results = compare_cli.main(["--checkpoint", str(out / "best"), "--seeds", "1", "--out", str(tmp_path / "cmp"),
                                "--no-plots"])
    assert set(results) == {"reference", algorithm}
    saved = json.loads((tmp_path / "cmp" / "results.json").read_text())
    assert saved["ratio_image_error_after_transient"] > 0


def test_shipped_mappo_policy_runs_in_the_harness_and_beats_standing_still():
    folder = torchrl_marl.SHIPPED / "mappo_random_leader"
    ck = torchrl_marl.load_marl_checkpoint(folder)
    env = omniform_env.make("random_leader")
    results, _ = evaluate(env, ck.policy(env), [0])
    zero, _ = evaluate(env, lambda obs: {a: np.zeros(2) for a in obs}, [0])
    err = results["summary"]["image_error_after_transient"]["mean"]
    assert err < 0.5 * zero["summary"]["image_error_after_transient"]["mean"]
    with pytest.raises(ValueError, match="trained on 2 followers"):
        ck.policy(omniform_env.make("random_leader", obs_mode="features"))


def test_load_marl_checkpoint_names_a_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a MAPPO/IPPO checkpoint"):
        torchrl_marl.load_marl_checkpoint(tmp_path)
