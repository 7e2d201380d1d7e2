"""Every bad input a clear error, the five early bugs fixed, the CLIs' one-line errors.

docs/reliability.md lists every case of :data:`CASES` and :data:`CLI_CASES` by label, and
:func:`test_reliability_table_lists_every_case` keeps the two in step.
"""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pettingzoo
import pytest
import yaml

import omniform_env
from omniform_env import FeedbackLinearizationPolicy, FormationBatch, FormationEnv, load_scenario
from omniform_env.cli import parse_overrides
from omniform_env.env.batch import ACTION_BOUND
from omniform_env.evaluation import EvalSettings
from omniform_env.rl.views import CentralisedFormationEnv, SingleFollowerEnv
from omniform_env.sim.scenario import MAX_STEPS, ScenarioError, scenario_files

ROOT = Path(__file__).resolve().parents[1]
PRETRAINED = ROOT / "baselines" / "pretrained" / "ppo_random_leader"
HAS = {name: importlib.util.find_spec(name) is not None for name in ("stable_baselines3", "supersuit")}


def _base() -> dict:
    return yaml.safe_load(scenario_files()["v_formation"].read_text())


def _write(tmp: Path, text: str | bytes, name: str = "bad.yaml") -> Path:
    path = tmp / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


def _follower_r_d(r_d: float) -> dict:
    d = _base()
    d["followers"][0]["r_d"] = r_d
    return d


def _stepped_env(scenario="v_formation"):
    env = FormationEnv(scenario)
    env.reset(seed=0)
    return env


def _view_step(view, action, **kwargs):
    env = view("random_leader", **kwargs)
    env.reset(seed=0)
    return env.step(action)


def _features_batch_with_variable(name, value):
    import os

    before = os.environ.get(name)
    os.environ[name] = value
    try:
        return FormationBatch("v_formation", 1, "features")
    finally:
        if before is None:
            del os.environ[name]
        else:
            os.environ[name] = before


def _sensor_with_backend(backend):
    from omniform_env.vision import FeatureSensor, SensorConfig

    return FeatureSensor(FormationBatch("v_formation", 1).world, SensorConfig(), backend=backend)


def _sb3_step(actions):
    from omniform_env.rl import make_sb3_vec_env

    venv = make_sb3_vec_env("random_leader", 2)
    venv.reset(seed=0)
    return venv.step(actions)


def _sb3_of_batch(batch, num_worlds):
    from omniform_env.rl import make_sb3_vec_env

    return make_sb3_vec_env(batch, num_worlds)


def _sb3(**kwargs):
    from omniform_env.rl import make_sb3_vec_env

    return make_sb3_vec_env("random_leader", **kwargs)


def _supersuit(n):
    from omniform_env.rl import supersuit_vec_env

    return supersuit_vec_env("random_leader", n)


def _ppo_config(**overrides):
    from omniform_env.rl.config import load_train_config

    return load_train_config("random_leader", overrides=overrides)


def _checkpoint_copy(tmp: Path, mutate) -> Path:
    folder = tmp / "ck"
    shutil.copytree(PRETRAINED, folder)
    mutate(folder)
    return folder


def _load_checkpoint(folder: Path):
    from omniform_env.rl.checkpoints import load_checkpoint

    return load_checkpoint(folder)


def _drop_normalizer(folder: Path) -> None:
    """Delete normalizer.npz and its manifest entry (a consistent folder, only the statistics missing)."""
    (folder / "normalizer.npz").unlink()
    manifest = json.loads((folder / "manifest.json").read_text())
    del manifest["files"]["normalizer.npz"]
    (folder / "manifest.json").write_text(json.dumps(manifest))


def _edit_config(**changes):
    def edit(folder: Path) -> None:
        cfg = yaml.safe_load((folder / "config.yaml").read_text())
        cfg.update(changes)
        (folder / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return edit


def _residual_checkpoint_copy(tmp: Path, mutate) -> Path:
    folder = tmp / "ck"
    shutil.copytree(ROOT / "baselines" / "pretrained" / "ppo_residual_random_leader", folder)
    mutate(folder)
    return folder


def _pickle_folder(tmp: Path) -> Path:
    """A folder laid out as stable-baselines3 saves (model.zip, config.yaml): refused before it is read."""
    folder = tmp / "sb3"
    shutil.copytree(PRETRAINED, folder)
    for name in ("policy.pt", "normalizer.npz", "manifest.json"):
        (folder / name).unlink()
    (folder / "model.zip").write_bytes(b"PK not read")
    return folder


def _followers_on_one_slot(n: int) -> dict:
    d = yaml.safe_load(scenario_files()["random_leader"].read_text())
    d["followers"] = [{"follows": "leader_0", "r_d": 0.6, "alpha_d": 0.3}]
    d["followers"] += [{"follows": "leader_0", "r_d": 0.6, "alpha_d": 0.3 + 1e-4 * k,
                        "init": {"slot_of": "follower_0"}} for k in range(1, n)]
    return d


def _with(name: str, **changes) -> dict:
    d = yaml.safe_load(scenario_files()[name].read_text())
    d.update(changes)
    return d


def _ppo_config_file(tmp: Path, block: dict) -> Path:
    from omniform_env.rl.config import PPO_CONFIG

    data = yaml.safe_load(PPO_CONFIG.read_text())
    data["my_recipe"] = block
    return _write(tmp, yaml.safe_dump(data), "ppo.yaml")


def _results_folder(tmp: Path, name: str = "results.json") -> Path:
    out = tmp / "done"
    out.mkdir(exist_ok=True)
    (out / name).write_text("{}")
    return out


def _config_without_scenario(folder: Path) -> None:
    cfg = yaml.safe_load((folder / "config.yaml").read_text())
    del cfg["scenario"]
    (folder / "config.yaml").write_text(yaml.safe_dump(cfg))


def _batch_reset_into(out, mode="oracle"):
    batch = FormationBatch("random_leader", 3, mode)
    obs = batch.reset(seed=0)
    return batch.reset(mask=np.array([True, False, False]), out=out(obs))


def _batch_reset_with_mask(mask):
    batch = FormationBatch("random_leader", 3)
    batch.reset(seed=0)
    return batch.reset(mask=np.asarray(mask))


# (label, needs, call(tmp_path), message pattern): each raises ValueError (ScenarioError, ConfigError) naming it
CASES = [
    # bugs 2-5 of the issue
    ("reset mask of the wrong length", None, lambda t: _batch_reset_with_mask([True, False]), r"mask must have shape \(3,\)"),
    ("integer reset mask", None, lambda t: _batch_reset_with_mask([0, 1, 1]), r"mask must be a boolean array .* int"),
    ("r_d < r_min (inside the blind disk)", None, lambda t: load_scenario(_follower_r_d(0.05)),
     r"followers\[0\]\.r_d must be > 0\.1, got 0\.05"),
    ("r_d >= r_max", None, lambda t: load_scenario(_follower_r_d(0.95)), r"followers\[0\]\.r_d must be < 0\.9"),
    # silently accepted before
    ("duration=1e9", None, lambda t: load_scenario("v_formation", duration=1e9),
     rf"duration must be at most {MAX_STEPS} steps of dt"),
    ("substeps=10**9", None, lambda t: load_scenario("v_formation", substeps=10**9), r"substeps must be <= 1000"),
    ("init.offset of 1e300", None, lambda t: load_scenario("random_leader", followers=[
        {"follows": "leader_0", "r_d": 0.5, "alpha_d": 0.3, "init": {"offset": [1e300, 0.0, 0.0]}}]),
     r"followers\[0\]\.init\.offset\[0\] must be at most 1e\+09 in magnitude"),
    ("leader speed of 1e300", None, lambda t: load_scenario("v_formation", leaders=[
        {"schedule": [{"t": 0.0, "v": 1e300, "omega": 0.0}]}]), r"leaders\[0\]\.schedule\[0\]\.v must be at most"),
    ("reward.error_scale=1e-320", None, lambda t: load_scenario("v_formation", reward={"error_scale": 1e-320}),
     r"reward\.error_scale must be >= 1e-12"),
    ("duplicate YAML key", None, lambda t: load_scenario(_write(t, "dt: 0.05\n" + scenario_files()["v_formation"]
                                                                .read_text())), r"duplicate key 'dt'"),
    ("scenario= beside a registered PettingZoo id", None,
     lambda t: pettingzoo.make("parallel", "omniform_env/VFormation-v0", scenario="wedge"),
     r"runs scenario 'v_formation'; scenario='wedge' cannot replace it"),
    ("scenario= beside a registered Gymnasium id", None,
     lambda t: gymnasium.make("omniform_env/RandomLeader-v0", scenario="wedge"), r"cannot replace it"),
    ("num_worlds=2.7", None, lambda t: FormationBatch("v_formation", 2.7), r"num_worlds must be an integer >= 1, got 2\.7"),
    ("num_worlds=True", None, lambda t: FormationBatch("v_formation", True), r"num_worlds must be an integer >= 1, got True"),
    ("learner=0.7", None, lambda t: SingleFollowerEnv("random_leader", learner=0.7), r"learner must be an integer"),
    ("obs_mode=''", None, lambda t: FormationEnv("v_formation", obs_mode=""), r"unknown obs_mode ''"),
    ("obs_mode=5", None, lambda t: FormationBatch("v_formation", obs_mode=5), r"unknown obs_mode 5"),
    ("string action", None, lambda t: _stepped_env().step({"follower_0": "ab", "follower_1": [0, 0]}),
     r"action of follower_0 must be real numbers of shape \(2,\), got 'ab'"),
    ("string number action", None, lambda t: _stepped_env().step({"follower_0": ["1", "0"], "follower_1": [0, 0]}),
     r"action of follower_0 must be real numbers"),
    ("complex action", None, lambda t: _stepped_env().step({"follower_0": [1 + 1j, 0], "follower_1": [0, 0]}),
     r"action of follower_0 must be real numbers .*complex"),
    ("EvalSettings(transient=nan)", None, lambda t: EvalSettings(transient=float("nan")),
     r"transient \[s\] must be a finite number >= 0"),
    ("EvalSettings(settle_tol=-1)", None, lambda t: EvalSettings(settle_tol=-1), r"settle_tol must be a finite number > 0"),
    # raw errors before
    ("reset(seed=-1)", None, lambda t: FormationEnv("v_formation").reset(seed=-1), r"seed must be an integer >= 0, got -1"),
    ("reset(seed='abc')", None, lambda t: FormationBatch("v_formation").reset(seed="abc"), r"seed must be an integer >= 0, got 'abc'"),
    ("reset(seed=1.5)", None, lambda t: FormationEnv("v_formation").reset(seed=1.5), r"seed must be an integer >= 0, got 1\.5"),
    ("Gymnasium view reset(seed=-1)", None, lambda t: gymnasium.make("omniform_env/RandomLeader-v0").reset(seed=-1),
     r"seed must be an integer >= 0, got -1"),
    ("None action", None, lambda t: _stepped_env().step({"follower_0": None, "follower_1": [0, 0]}),
     r"action of follower_0 must be real numbers of shape \(2,\), got None"),
    ("actions not a dict", None, lambda t: _stepped_env().step([[0, 0], [0, 0]]), r"actions must be a dict of agent name"),
    ("batch actions None", None, lambda t: FormationBatch("v_formation").step(None), r"actions must be real numbers"),
    ("batch actions list of the wrong shape", None, lambda t: FormationBatch("v_formation").step([0.0, 0.0]),
     r"actions must have shape \(1, 2, 2\), got shape \(2,\)"),
    ("centralised view: action of the wrong size", None, lambda t: _view_step(CentralisedFormationEnv, np.zeros(3)),
     r"action must have shape \(4,\), got shape \(3,\)"),
    ("centralised view: None action", None, lambda t: _view_step(CentralisedFormationEnv, None), r"action must be real numbers"),
    ("single-follower view: action of the wrong size", None, lambda t: _view_step(SingleFollowerEnv, [1.0, 2.0, 3.0]),
     r"action must have shape \(2,\), got shape \(3,\)"),
    ("single-follower view: string action", None, lambda t: _view_step(SingleFollowerEnv, "ab"), r"action must be real numbers"),
    ("learner='a'", None, lambda t: SingleFollowerEnv("random_leader", learner="a"), r"learner must be an integer in \[0, 1\], got 'a'"),
    ("learner=2 (of 2 followers)", None, lambda t: SingleFollowerEnv("random_leader", learner=2), r"learner must be an integer in \[0, 1\], got 2"),
    ("num_worlds=None", None, lambda t: FormationBatch("v_formation", None), r"num_worlds must be an integer >= 1, got None"),
    ("non-UTF-8 YAML file", None, lambda t: load_scenario(_write(t, b"name: \xff\xfe\n")), r"not UTF-8 text"),
    ("YAML file that is a list", None, lambda t: load_scenario(_write(t, "- 1\n- 2\n")), r"must be a mapping of keys, got list"),
    ("YAML key that is a number", None, lambda t: load_scenario(_write(t, scenario_files()["v_formation"].read_text()
                                                                       + "7: seven\n")), r"unknown key 7"),
    ("scenario_overrides with a non-string key", None, lambda t: __import__("omniform_env.env", fromlist=["TaskSpec"])
     .TaskSpec.from_config({"scenario": "v_formation", "scenario_overrides": {1: 2}}),
     r"scenario_overrides must be a mapping of scenario keys"),
    ("reference policy gain k1='a'", None, lambda t: FeedbackLinearizationPolicy(FormationEnv("v_formation"), k1="a"),
     r"k1 \(gain\) must be a finite number > 0\.0, got 'a'"),
    ("reference policy action_scale='ab'", None,
     lambda t: FeedbackLinearizationPolicy(FormationEnv("v_formation"), action_scale="ab"), r"action_scale must be two positive"),
    ("evaluate(seeds=5)", None, lambda t: __import__("omniform_env.evaluation", fromlist=["evaluate"]).evaluate(
        FormationEnv("v_formation"), FeedbackLinearizationPolicy(FormationEnv("v_formation")), 5),
     r"seeds must be an iterable of seeds \(e\.g\. range\(5\)\), got 5"),
    ("--set 'dt=[1'", None, lambda t: parse_overrides(["dt=[1"]), r"override 'dt=\[1': the value '\[1' is not valid YAML"),
    ("--set 'a..b=1'", None, lambda t: parse_overrides(["a..b=1"]), r"empty key part"),
    ("evaluation seed -1", None, lambda t: __import__("omniform_env.evaluation", fromlist=["evaluate"]).evaluate(
        FormationEnv("v_formation"), FeedbackLinearizationPolicy(FormationEnv("v_formation")), [-1]),
     r"evaluation seed must be an integer >= 0, got -1"),
    ("SB3VecEnv: actions of the wrong size", "stable_baselines3", lambda t: _sb3_step(np.zeros((3, 2))),
     r"actions \(one row per slot\) must have shape \(4, 2\), got shape \(3, 2\)"),
    ("SB3VecEnv: string actions", "stable_baselines3", lambda t: _sb3_step(np.array([["a", "b"]] * 4)),
     r"must be real numbers"),
    ("SB3VecEnv: residual_scale='a'", "stable_baselines3", lambda t: _sb3(residual_scale="a"),
     r"residual_scale \(None or a number\) must be a finite number > 0.0, got 'a'"),
    ("SB3VecEnv: num_worlds=0", "stable_baselines3", lambda t: _sb3(num_worlds=0), r"num_worlds must be an integer"),
    ("SB3VecEnv(FormationBatch(..., 1), 5)", "stable_baselines3",
     lambda t: _sb3_of_batch(FormationBatch("random_leader", 1), 5),
     r"num_worlds=5 beside a FormationBatch of 1 worlds: the batch sets the number of worlds"),
    ("SB3VecEnv: seed(-1)", "stable_baselines3", lambda t: _sb3(num_worlds=1).seed(-1), r"seed must be an integer >= 0"),
    ("SuperSuit num_copies=0", "supersuit", lambda t: _supersuit(0), r"num_copies must be an integer >= 1, got 0"),
    ("SuperSuit num_copies=-1", "supersuit", lambda t: _supersuit(-1), r"num_copies must be an integer >= 1, got -1"),
    ("--set ppo.learning_rate=abc", "stable_baselines3", lambda t: _ppo_config(ppo={"learning_rate": "abc"}),
     r"ppo\.learning_rate must be a number, got 'abc'"),
    ("ppo.n_steps=1.5", "stable_baselines3", lambda t: _ppo_config(ppo={"n_steps": 1.5}), r"ppo\.n_steps must be an integer"),
    ("ppo.gamma=2", "stable_baselines3", lambda t: _ppo_config(ppo={"gamma": 2.0}), r"ppo\.gamma must be >= 0\.0 and <= 1\.0"),
    ("ppo.seed (set by the top-level key)", "stable_baselines3", lambda t: _ppo_config(ppo={"seed": 1}),
     r"ppo\.seed cannot be set in the ppo block: it is set by seed"),
    ("ppo.rollout_buffer_class (a Python object)", "stable_baselines3",
     lambda t: _ppo_config(ppo={"rollout_buffer_class": "RolloutBuffer"}), r"ppo\.rollout_buffer_class must be null, got 'RolloutBuffer' \(its other values are Python objects"),
    ("policy.net_arch=[64, 'x']", "stable_baselines3", lambda t: _ppo_config(policy={"net_arch": [64, "x"]}),
     r"policy\.net_arch must be a list of integers or a mapping or null, got \[64, 'x'\]"),
    ("eval.seeds=0", "stable_baselines3", lambda t: _ppo_config(eval={"seeds": 0}), r"eval\.seeds must be an integer >= 1"),
    ("scenario_overrides with a bad scenario key", "stable_baselines3",
     lambda t: _ppo_config(scenario_overrides={"rewrd": {}}), r"scenario_overrides / obs_mode: .*unknown key rewrd"),
    ("checkpoint: normalize.obs without normalizer.npz", "stable_baselines3",
     lambda t: _load_checkpoint(_checkpoint_copy(t, _drop_normalizer)),
     r"config\.yaml says normalize\.obs: true, but there is no normalizer\.npz"),
    ("checkpoint: corrupt config.yaml", "stable_baselines3",
     lambda t: _load_checkpoint(_checkpoint_copy(t, lambda f: (f / "config.yaml").write_text("ppo: [1\n"))),
     r"config\.yaml: not valid YAML"),
    ("checkpoint: config.yaml without scenario", "stable_baselines3",
     lambda t: _load_checkpoint(_checkpoint_copy(t, _config_without_scenario)), r"config\.yaml: the PPO config has no 'scenario' key"),
    ("checkpoint: corrupt normalizer.npz", "stable_baselines3",
     lambda t: _load_checkpoint(_checkpoint_copy(t, lambda f: (f / "normalizer.npz").write_bytes(b"not npz"))),
     r"normalizer\.npz does not match its SHA-256 in manifest\.json"),
    ("checkpoint: corrupt policy.pt", "stable_baselines3",
     lambda t: _load_checkpoint(_checkpoint_copy(t, lambda f: (f / "policy.pt").write_bytes(b"PK junk"))),
     r"policy\.pt does not match its SHA-256"),
    ("checkpoint: config.yaml edited to another obs_mode of the same width", "stable_baselines3",
     lambda t: _load_checkpoint(_checkpoint_copy(t, _edit_config(obs_mode="segmented"))),
     r"trained for obs_mode 'oracle', but config\.yaml says 'segmented'"),
    ("checkpoint: normalizer.npz copied from another run", "stable_baselines3",
     lambda t: _load_checkpoint(_checkpoint_copy(t, lambda f: shutil.copy(
         ROOT / "baselines" / "pretrained" / "ppo_v_formation" / "normalizer.npz", f))),
     r"normalizer\.npz does not match its SHA-256"),
    ("checkpoint: residual_scale set to null", "stable_baselines3",
     lambda t: _load_checkpoint(_residual_checkpoint_copy(t, _edit_config(residual_scale=None))),
     r"trained for residual_scale 0\.05, but config\.yaml says None"),
    ("checkpoint: SB3 pickle folder without trust_pickle", "stable_baselines3",
     lambda t: _load_checkpoint(_pickle_folder(t)),
     r"stable-baselines3 pickle checkpoint .*would run any code .*--trust-pickle"),
    ("checkpoint on observations of another size", "stable_baselines3",
     lambda t: __import__("omniform_env.rl", fromlist=["checkpoint_policy"]).checkpoint_policy(
         PRETRAINED, env=FormationEnv("random_leader", obs_mode="features")),
     r"trained on obs_mode 'oracle' observations of shape \(15,\), but the environment .* gives shape"),
    ("reference policy on obs_mode image", None,
     lambda t: FeedbackLinearizationPolicy(FormationEnv("v_formation", obs_mode="image")),
     r"reads the summary layout or features observations \(obs_mode oracle, features, segmented, image_segmented\), not obs_mode 'image'"),
    ("OMNIFORM_ENV_BACKEND=cuda", None, lambda t: _features_batch_with_variable("OMNIFORM_ENV_BACKEND", "cuda"),
     r"OMNIFORM_ENV_BACKEND must be one of auto, numpy, numba, got 'cuda'"),
    ("OMNIFORM_ENV_THREADS=0", None, lambda t: _features_batch_with_variable("OMNIFORM_ENV_THREADS", "0"),
     r"OMNIFORM_ENV_THREADS must be an integer from 1 to 1024 or 'auto', got '0'"),
    ("OMNIFORM_ENV_THREADS=1000000000", None,
     lambda t: _features_batch_with_variable("OMNIFORM_ENV_THREADS", "1000000000"),
     r"OMNIFORM_ENV_THREADS must be an integer from 1 to 1024 or 'auto', got '1000000000'"),
    ("FormationEnv reset(options='fast')", None, lambda t: FormationEnv("v_formation").reset(options="fast"),
     r"reset\(\) options must be None or a mapping, got 'fast'"),
    ("Gymnasium view reset(options=3)", None,
     lambda t: gymnasium.make("omniform_env/RandomLeader-v0").reset(options=3),
     r"reset\(\) options must be None or a mapping, got 3"),
    ("FeatureSensor backend='gpu'", None, lambda t: _sensor_with_backend("gpu"),
     r"backend must be one of auto, numpy, numba, got 'gpu'"),
    ("sensor.compiled_pipeline=2", None,
     lambda t: FormationEnv("v_formation", obs_mode="segmented", sensor={"compiled_pipeline": 2}),
     r"sensor\.compiled_pipeline must be 0 or 1 \(or true or false\), got 2"),
    ("reset(mask, out=) of another shape", None, lambda t: _batch_reset_into(lambda obs: obs[:2]),
     r"out must be this batch's latest observation, a float32 array of shape \(3, 2, 15\); got ndarray float32 "
     r"\(2, 2, 15\)"),
    ("reset(mask, out=) read-only", None, lambda t: _batch_reset_into(_read_only),
     r"out is read-only: reset updates it in place"),
    ("reset(mask, out=) read-only (features)", None, lambda t: _batch_reset_into(_read_only, "features"),
     r"out is read-only"),
    ("end_episode integer mask", None, lambda t: FormationBatch("random_leader", 2).end_episode(np.array([1, 0])),
     r"mask must be a boolean array of shape \(2,\), got dtype int"),
    ("end_episode mask of the wrong length", None,
     lambda t: FormationBatch("random_leader", 2).end_episode(np.array([True, False, True])),
     r"mask must have shape \(2,\) \(one entry per world\), got shape \(3,\)"),
    ("infos(keys='image_error')", None, lambda t: FormationBatch("random_leader").infos(keys="image_error"),
     r"keys must be a list of info keys, got the string 'image_error' \(for one key: \['image_error'\]\)"),
    ("two identical followers", None, lambda t: load_scenario(_with("random_leader", followers=[
        {"follows": "leader_0", "r_d": 0.6, "alpha_d": 0.3}] * 2)),
     r"followers\[0\] and followers\[1\] follow 'leader_0' at the same desired pixel"),
    ("robot_radius: 100", None, lambda t: load_scenario("random_leader", robot_radius=100),
     r"robot_radius must be < 1\.\d+ \(half the ground distance of followers\[\d\]'s desired slot"),
    ("init.slot_of naming the follower itself", None, lambda t: load_scenario(_with("random_leader", followers=[
        {"follows": "leader_0", "r_d": 0.6, "alpha_d": 0.3, "init": {"slot_of": "follower_0"}}])),
     r"followers\[0\]\.init\.slot_of names itself"),
    ("2,000 followers on one slot", None, lambda t: load_scenario(_followers_on_one_slot(2000)),
     r"followers\[0\] and followers\[1\] start at the same place beside 'leader_0'"),
    ("YAML nested 2,000 levels", None, lambda t: load_scenario(_write(t, "a: " + "[" * 2000 + "]" * 2000 + "\n")),
     r"bad\.yaml: nested too deeply to parse"),
    ("ppo device: tpu", "stable_baselines3", lambda t: _ppo_config(device="tpu"),
     r"device must be cpu, cuda, cuda:<index>, mps or auto, got 'tpu'"),
    ("policy.net_arch=[0]", "stable_baselines3", lambda t: _ppo_config(policy={"net_arch": [0]}),
     r"policy\.net_arch: each layer size must be an integer >= 1, got \[0\]"),
    ("a recipe naming an unknown scenario", "stable_baselines3",
     lambda t: __import__("omniform_env.rl.config", fromlist=["load_train_config"]).load_train_config(
         path=_ppo_config_file(t, {"scenario": "nowhere"})),
     r"the 'my_recipe' block trains on unknown scenario 'nowhere'"),
]


def _read_only(obs):
    obs.flags.writeable = False
    return obs


@pytest.mark.parametrize("label, needs, call, pattern", CASES, ids=[c[0] for c in CASES])
def test_bad_input_gets_a_clear_error(tmp_path, label, needs, call, pattern):
    if needs is not None and not HAS[needs]:
        pytest.skip(f"needs {needs}")
    with pytest.raises(ValueError, match=pattern):
        call(tmp_path)


# (label, command, argv, pattern of the one stderr line)
CLI_CASES = [
    ("evaluate --transient nan", "evaluate", ["--transient", "nan"], r"--transient: must be a finite number >= 0, got 'nan'"),
    ("evaluate --transient -5", "evaluate", ["--transient", "-5"], r"--transient: must be a finite number >= 0, got '-5'"),
    ("evaluate --settle-tol -1", "evaluate", ["--settle-tol", "-1"], r"--settle-tol: must be a finite number > 0"),
    ("evaluate --seed-start -1", "evaluate", ["--seed-start", "-1"], r"--seed-start: must be an integer >= 0, got '-1'"),
    ("evaluate --seeds 0", "evaluate", ["--seeds", "0"], r"--seeds: must be an integer from 1 to 10000, got '0'"),
    ("evaluate --seeds 1000000000", "evaluate", ["--seeds", "1000000000"],
     r"--seeds: must be an integer from 1 to 10000, got '1000000000'"),
    ("evaluate --out onto a folder that holds results", "evaluate",
     lambda t: ["--out", str(_results_folder(t))], r"--out .*done already holds results \(results\.json\): pass --overwrite"),
    ("compare --out onto a folder that holds results", "compare",
     lambda t: ["--checkpoint", "ppo_random_leader", "--out", str(_results_folder(t, "config.yaml"))],
     r"--out .*done already holds results \(config\.yaml\)"),
    ("train --out onto a folder that holds a run", "train",
     lambda t: ["--out", str(_results_folder(t, "evaluations.json"))], r"already holds results \(evaluations\.json\)"),
    ("evaluate --out onto an existing file", "evaluate",
     lambda t: ["--out", str(_write(t, "x", "results.txt"))], r"--out .*results\.txt is a file, not a folder"),
    ("evaluate --out /proc/x", "evaluate", ["--out", "/proc/omniform_x"], r"--out /proc/omniform_x cannot be written"),
    ("evaluate --video-every without --video", "evaluate", ["--video-every", "5"],
     r"--video-every needs --video \(the file to write\)"),
    ("compare --checkpoint of an SB3 pickle folder without --trust-pickle", "compare",
     lambda t: ["--checkpoint", str(_pickle_folder(t))], r"pickle checkpoint .*pass --trust-pickle"),
    ("evaluate --set 'dt=[1'", "evaluate", ["--set", "dt=[1"], r"override 'dt=\[1': the value '\[1' is not valid YAML"),
    ("evaluate --set actuators.vmax=2", "evaluate", ["--set", "actuators.vmax=2"], r"unknown key actuators\.vmax"),
    ("evaluate --scenario nowhere", "evaluate", ["--scenario", "nowhere"], r"unknown task 'nowhere'"),
    ("evaluate --policy nowhere", "evaluate", ["--policy", "nowhere", "--seeds", "1"], r"unknown policy 'nowhere'"),
    ("compare --checkpoint of a missing folder", "compare", ["--checkpoint", "/nonexistent/ck"],
     r"checkpoint '/nonexistent/ck' is neither a folder nor a shipped policy \(shipped: .*ppo_random_leader"),
    ("train --set ppo.learning_rate=abc", "train", ["--set", "ppo.learning_rate=abc"],
     r"ppo\.learning_rate must be a number, got 'abc'"),
    ("train --num-worlds 0", "train", ["--num-worlds", "0"], r"--num-worlds: must be an integer >= 1"),
    ("benchmark --worlds 0", "benchmark", ["--worlds", "0"], r"--worlds: must be an integer >= 1"),
]


@pytest.mark.parametrize("label, command, argv, pattern", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_user_error_is_one_line_and_status_2(capsys, tmp_path, label, command, argv, pattern):
    from omniform_env import cli

    if command in ("compare", "train") and not HAS["stable_baselines3"]:
        pytest.skip("needs stable_baselines3")
    module = importlib.import_module(f"omniform_env.cli.{command}")
    argv = argv(tmp_path) if callable(argv) else argv
    out = [] if command == "benchmark" or "--out" in argv else ["--out", str(tmp_path / "out")]
    try:
        status = cli.run(module.main, argv + out)
    except SystemExit as exc:  # argparse: a bad flag value
        status = exc.code
    err = capsys.readouterr().err.strip()
    assert status == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert re.search(pattern, err), err


def test_python_m_omniform_env_exits_2_with_one_line(tmp_path):
    """The real command line: ``python -m omniform_env evaluate --transient nan`` (a fresh interpreter)."""
    proc = subprocess.run([sys.executable, "-m", "omniform_env", "evaluate", "--transient", "nan", "--out",
                           str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "python -m omniform_env evaluate: error: argument --transient: must be a finite number >= 0, got 'nan' "
        "(--help lists the flags)"]
    proc = subprocess.run([sys.executable, "-m", "omniform_env", "evaluate", "--set", "dt=0", "--out",
                           str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip() == (
        "omniform_env evaluate: error: v_formation.yaml: dt must be > 0.0, got 0")
    proc = subprocess.run([sys.executable, "-m", "omniform_env", "nonsense"], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and "unknown command 'nonsense'" in proc.stderr


def test_reliability_table_lists_every_case():
    """docs/reliability.md: one row per case above, by label (and no row for a case that does not exist)."""
    text = (ROOT / "docs" / "reliability.md").read_text()
    text = text[:text.index("## Tests that could not fail")]  # the tables of inputs come first
    rows = set(re.findall(r"^\| `([^`]+)` \|", text, flags=re.M))
    labels = {c[0] for c in CASES} | {c[0] for c in CLI_CASES}
    assert labels - rows == set(), f"cases missing from docs/reliability.md: {sorted(labels - rows)}"
    assert rows - labels == set(), f"rows of docs/reliability.md with no case: {sorted(rows - labels)}"


# ----------------------------------------------------------------------------- the five early bugs


def test_bug1_gymnasium_time_limit_comes_from_the_loaded_scenario():
    """``gymnasium.make(id, duration=60.0)`` runs 600 steps (the shipped scenario's 400 would end it at 40 s)."""
    env = gymnasium.make("omniform_env/RandomLeader-v0", duration=60.0)
    assert env.spec.max_episode_steps is None
    obs, _ = env.reset(seed=0)
    batch = env.unwrapped.batch
    policy = FeedbackLinearizationPolicy(batch)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(policy.act(obs.reshape(2, -1)).reshape(-1))
        steps += 1
    assert (steps, terminated, truncated) == (600, False, True)
    assert info["time"] == pytest.approx(60.0)
    env = gymnasium.make("omniform_env/RandomLeader-v0", view="single_follower", dt=0.05, duration=2.0)
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        steps, done = steps + 1, terminated or truncated
    assert steps == 40 and truncated


def test_bug2_bad_reset_mask_changes_nothing():
    batch = FormationBatch("random_leader", 3)
    batch.reset(seed=0)
    batch.step(np.full((3, 2, 2), 0.4))
    before = (batch.world.poses.copy(), batch.world.time.copy(), batch.last_action.copy(),
              batch.obs_model.observe().copy(), batch.running.copy())
    for mask in ([True, False], np.array([1, 0, 1]), [[True, True, True]]):
        with pytest.raises(ValueError, match="mask"):
            batch.reset(mask=mask)
        after = (batch.world.poses, batch.world.time, batch.last_action, batch.obs_model.observe(), batch.running)
        for a, b in zip(before, after):
            np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="seed"):
        batch.reset(seed=-1, mask=np.array([True, False, False]))
    np.testing.assert_array_equal(batch.world.poses, before[0])
    batch.reset(mask=np.array([False, True, False]))  # a good mask resets world 1 only
    assert batch.world.time.tolist() == [pytest.approx(0.1), 0.0, pytest.approx(0.1)]
    assert batch.last_action[1].tolist() == [[0.0, 0.0], [0.0, 0.0]] and batch.last_action[0, 0, 0] == 0.4


def test_bug3_checkpoint_without_its_normaliser_or_on_another_obs_size_is_refused(tmp_path):
    pytest.importorskip("stable_baselines3")
    from omniform_env.rl.checkpoints import checkpoint_policy, load_checkpoint
    from omniform_env.rl.config import ConfigError

    folder = _checkpoint_copy(tmp_path, _drop_normalizer)
    with pytest.raises(ConfigError, match=re.escape(f"checkpoint {folder} refused: config.yaml says normalize.obs: "
                                                    f"true, but there is no normalizer.npz")):
        load_checkpoint(folder)
    ck = load_checkpoint(PRETRAINED)
    for mode in ("features",):
        with pytest.raises(ConfigError, match=r"obs_mode 'oracle' .*shape \(15,\).*--obs-mode oracle"):
            checkpoint_policy(ck, env=FormationEnv("random_leader", obs_mode=mode))
    # the summary layout of "segmented" has the oracle's size: allowed (the policy reads the same fields)
    policy = checkpoint_policy(ck, env=FormationEnv("random_leader", obs_mode="segmented"))
    obs = FormationEnv("random_leader").batch.reset(seed=0)[0]
    assert np.isfinite(policy.act(obs)).all()


def test_bug4_desired_pixel_in_the_blind_disk_is_refused_at_load():
    with pytest.raises(ScenarioError, match=r"followers\[0\]\.r_d must be > 0\.1, got 0\.05"):
        load_scenario(_follower_r_d(0.05))
    with pytest.raises(ScenarioError, match=r"r_d must be > 0\.3"):
        load_scenario("v_formation", camera={"r_min": 0.3, "r_max": 0.9}, followers=[
            {"follows": "leader_0", "r_d": 0.25, "alpha_d": 0.3}])
    # just outside the blind disk: the follower starts in its slot and is still running after a step
    env = FormationEnv(_follower_r_d(0.11))
    env.reset(seed=0)
    _, _, term, _, _ = env.step({a: np.zeros(2) for a in env.agents})
    assert not any(term.values())


@pytest.mark.parametrize("scenario", sorted(scenario_files()))
@pytest.mark.parametrize("magnitude", [1e5, 1e38, 1e300, np.finfo(np.float64).max])
def test_bug5_huge_finite_actions_give_finite_steps(scenario, magnitude):
    batch = FormationBatch(scenario, 2)
    batch.reset(seed=0)
    sign = np.where(np.arange(batch.num_followers) % 2 == 0, 1.0, -1.0)[None, :, None]
    for _ in range(5):
        obs, reward, _, _ = batch.step(np.broadcast_to(magnitude * sign, (2, batch.num_followers, 2)))
        assert np.isfinite(obs).all() and np.isfinite(reward).all() and np.isfinite(batch.state()).all()
    limit = 1.0 if batch.scenario.actuator_limits else ACTION_BOUND
    assert np.abs(batch.last_action).max() <= limit
    assert np.isfinite(batch.world.poses).all()


def test_action_bound_is_what_the_unsaturated_reference_uses():
    """Without limits the batch and the reference policy clip at the same bound."""
    env = FormationEnv("v_formation")
    assert FeedbackLinearizationPolicy(env).limit == ACTION_BOUND
    env.reset(seed=0)
    _, _, _, _, infos = env.step({"follower_0": np.array([5e3, 0.0]), "follower_1": np.array([3.0, 0.0])})
    np.testing.assert_allclose(infos["follower_0"]["command"], [ACTION_BOUND * 2.0, 0.0])
    np.testing.assert_allclose(infos["follower_1"]["command"], [6.0, 0.0])


def test_duplicate_keys_are_refused_in_every_yaml_the_package_reads(tmp_path):
    from omniform_env.sim.scenario import read_yaml

    path = _write(tmp_path, "a: 1\nb: {c: 1, c: 2}\n")
    with pytest.raises(ScenarioError, match=r"duplicate key 'c'"):
        read_yaml(path)
    assert read_yaml(_write(tmp_path, "a: 1\nb: {c: 1, d: 2}\n", "good.yaml")) == {"a": 1, "b": {"c": 1, "d": 2}}


def test_registered_ids_still_take_overrides():
    env = pettingzoo.make("parallel", "omniform_env/VFormation-v0", dt=0.1)
    assert env.scenario.name == "v_formation" and env.scenario.dt == 0.1
    view = gymnasium.make("omniform_env/Wedge-v0", view="single_follower", learner=3)
    assert view.unwrapped.learner == 3 and view.unwrapped.scenario.name == "wedge"
    assert omniform_env.make("omniform_env/Wedge-v0").scenario.name == "wedge"


def test_a_shipped_scenario_records_its_place_in_the_package_not_a_machine_path(tmp_path):
    # results' config.yaml carry scenario_source: it must read the same on every machine
    assert load_scenario("v_formation").source == "configs/scenarios/v_formation.yaml"
    assert load_scenario("v_formation", dt=0.1).source == "configs/scenarios/v_formation.yaml"
    own = _write(tmp_path, scenario_files()["v_formation"].read_text(), "mine.yaml")
    assert load_scenario(str(own)).source == str(own)


@pytest.mark.parametrize("compiled", [0, 1])
def test_large_actions_keep_segmented_observations_finite(compiled):
    """A lost robot's prediction under +-1e3 actions stays in float32's range (it reached inf at step 17)."""
    if compiled:
        pytest.importorskip("numba")
    batch = FormationBatch("v_formation", 4, "segmented", sensor={"compiled_pipeline": compiled})
    rng = np.random.default_rng(0)
    obs = batch.reset(seed=0)
    for _ in range(30):
        obs, reward, _, truncated = batch.step(rng.choice([-1.0, 1.0], (4, batch.num_followers, 2)) * 1e3)
        assert np.isfinite(obs).all() and np.isfinite(reward).all()
        done = truncated | ~batch.world.alive.any(axis=1)
        if done.any():
            obs = batch.reset(mask=done)


def test_step_before_reset_or_past_truncation_is_refused_and_changes_nothing():
    batch = FormationBatch("random_leader", 2)
    zeros = np.zeros((2, 2, 2))
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\): reset the batch first"):
        batch.step(zeros)
    with pytest.raises(ValueError, match="actions must have shape"):  # a bad value is named first
        batch.step(np.zeros(3))
    batch.reset(seed=0)
    for _ in range(batch.scenario.num_steps):
        _, _, _, truncated = batch.step(zeros)
    assert truncated.all()
    before = (batch.world.poses.copy(), batch.world.time.copy(), batch.world.step_count.copy())
    with pytest.raises(RuntimeError, match=r"step\(\) called on world 0, which truncated after 400 steps"):
        batch.step(zeros)
    for a, b in zip(before, (batch.world.poses, batch.world.time, batch.world.step_count)):
        np.testing.assert_array_equal(a, b)
    batch.reset(mask=np.array([True, False]))
    with pytest.raises(RuntimeError, match=r"world 1, which truncated"):
        batch.step(zeros)
    batch.reset(mask=np.array([False, True]))
    batch.step(zeros)
    assert batch.world.step_count.tolist() == [1, 1]


def test_sb3_vec_env_step_before_reset_is_refused():
    pytest.importorskip("stable_baselines3")
    from omniform_env.rl import make_sb3_vec_env

    venv = make_sb3_vec_env("random_leader", 2)
    with pytest.raises(RuntimeError, match=r"SB3VecEnv\.step\(\) called before reset\(\)"):
        venv.step(np.zeros((4, 2)))
    assert make_sb3_vec_env(FormationBatch("random_leader", 3)).num_envs == 6  # the batch's own worlds


@pytest.mark.parametrize("mode", ["oracle", "features"])
def test_reset_into_a_read_only_out_changes_nothing(mode):
    batch = FormationBatch("random_leader", 3, mode)
    batch.reset(seed=0)
    obs, *_ = batch.step(np.full((3, 2, 2), 0.3))
    before = (batch.world.poses.copy(), batch.world.time.copy(), obs.copy(), batch.obs_model.observe().copy())
    obs.flags.writeable = False
    with pytest.raises(ValueError, match="out is read-only"):
        batch.reset(mask=np.array([True, False, False]), out=obs)
    after = (batch.world.poses, batch.world.time, obs, batch.obs_model.observe())
    for a, b in zip(before, after):
        np.testing.assert_array_equal(a, b)


def test_reset_options_have_no_effect_and_say_so():
    """A mapping of reset options is accepted (PettingZoo's api_test passes one) with a warning naming its keys."""
    env = FormationEnv("v_formation")
    plain, _ = env.reset(seed=3)
    with pytest.warns(UserWarning, match=r"no effect here, got keys \['dt'\]"):
        warned, _ = env.reset(seed=3, options={"dt": 0.1})
    assert all(np.array_equal(plain[a], warned[a]) for a in plain) and env.scenario.dt == 0.05
