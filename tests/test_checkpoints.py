"""The checkpoint format: loads without unpickling, refuses what does not belong together, writes atomically.

Also: stable-baselines3 pickle folders load only with ``trust_pickle`` (a folder this test
makes, not a shipped one), convert to the safe format acting the same, and the shipped
policies are found by name, from a clone and from the installed wheel.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402

from omniform_env import FormationEnv  # noqa: E402
from omniform_env.rl import checkpoints  # noqa: E402
from omniform_env.rl.checkpoints import (  # noqa: E402
    MANIFEST,
    PickleCheckpointWarning,
    checkpoint_policy,
    convert_checkpoint,
    load_checkpoint,
    make_policy,
    resolve_checkpoint,
    save_checkpoint,
    shipped_policies,
)
from omniform_env.rl.config import ConfigError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "baselines" / "pretrained"


def _obs():
    return FormationEnv("random_leader").batch.reset(seed=0)[0]


def _copy(tmp: Path, name: str = "ppo_random_leader") -> Path:
    return Path(shutil.copytree(SHIPPED / name, tmp / name))


def _rehash(folder: Path, name: str) -> None:
    """Update ``name``'s hash in the manifest, as someone tampering with it would."""
    manifest = json.loads((folder / MANIFEST).read_text())
    manifest["files"][name] = checkpoints._sha256(folder / name)
    (folder / MANIFEST).write_text(json.dumps(manifest))


def _pickle_folder(tmp: Path) -> Path:
    """A stable-baselines3 pickle checkpoint (model.zip, vecnormalize.pkl, config.yaml) of an untrained policy."""
    from omniform_env.rl.training import build_model, load_train_config, make_training_env

    cfg = load_train_config("random_leader", overrides={"num_worlds": 1, "ppo": {"n_steps": 64, "batch_size": 128}})
    venv = make_training_env(cfg)
    model = build_model(cfg, venv)
    venv.obs_rms.mean[:] = np.linspace(-1.0, 1.0, venv.obs_rms.mean.size)  # statistics that matter
    folder = tmp / "sb3"
    folder.mkdir()
    model.save(folder / "model.zip")
    venv.save(str(folder / "vecnormalize.pkl"))
    (folder / "config.yaml").write_text(yaml.safe_dump(dict(cfg, checkpoint={"timesteps": 0}), sort_keys=False))
    return folder


class _Payload:
    """Unpickling this writes a file: the proof that a load ran code."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (Path.write_text, (Path(self.marker), "ran"))


# ----------------------------------------------------------------------------- the format


def test_shipped_policies_are_in_the_safe_format_and_small():
    names = shipped_policies()
    assert {"ppo_random_leader", "ppo_v_formation", "ppo_random_leader_features"} <= set(names)
    for name, folder in names.items():
        files = {p.name for p in folder.iterdir()}
        assert {"policy.pt", "config.yaml", MANIFEST} <= files and not files & {"model.zip", "vecnormalize.pkl"}, name
        manifest = json.loads((folder / MANIFEST).read_text())
        # an LSTM of 64 for the actor and one for the critic: about 60k weights
        limit = 300_000 if manifest["trained_for"].get("algorithm") == "recurrent_ppo" else 200_000
        if name == "ppo_image_cnn_random_leader":  # NatureCNN on 64 px frames: 379k weights (1.5 MB), over the MLPs'
            limit = 1_600_000
        assert sum(p.stat().st_size for p in folder.iterdir()) < limit, name
        assert manifest["trained_for"]["scenario"] == "random_leader" or name == "ppo_v_formation"
        assert manifest["trained_for"]["action_space"] == {"shape": [2], "dtype": "float32"}


def test_save_and_load_round_trip_without_pickle(tmp_path, monkeypatch):
    ck = load_checkpoint(SHIPPED / "ppo_random_leader")
    copy = save_checkpoint(ck.model, ck.normalizer, ck.config, tmp_path / "copy")
    manifest = json.loads((copy / MANIFEST).read_text())
    assert set(manifest["files"]) == {"policy.pt", "normalizer.npz", "config.yaml"}
    assert manifest["trained_for"]["obs_mode"] == "oracle" and manifest["trained_for"]["normalize_obs"] is True
    assert manifest["trained_for"]["observation_space"] == {"shape": [15], "dtype": "float32"}
    # SB3's pickle loaders are never called (the payload tests below show nothing else unpickles)
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    monkeypatch.setattr(PPO, "load", lambda *a, **k: pytest.fail("PPO.load called"))
    monkeypatch.setattr(VecNormalize, "load", lambda *a, **k: pytest.fail("VecNormalize.load called"))
    again = load_checkpoint(copy)
    a, b = ck.model.policy.state_dict(), again.model.policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    np.testing.assert_array_equal(checkpoint_policy(ck).act(_obs()), checkpoint_policy(again).act(_obs()))
    assert again.model.num_timesteps == ck.model.num_timesteps > 0


def test_a_save_replaces_the_folder_whole_and_a_failed_one_changes_nothing(tmp_path, monkeypatch):
    ck = load_checkpoint(SHIPPED / "ppo_random_leader")
    folder = save_checkpoint(ck.model, ck.normalizer, ck.config, tmp_path / "best")
    (folder / "stale.txt").write_text("from the old save")
    before = {p.name: p.read_bytes() for p in folder.iterdir()}

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # a kill in the middle of the save, after policy.pt was written

    monkeypatch.setattr(np, "savez", killed)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(ck.model, ck.normalizer, dict(ck.config, seed=99), folder)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # the old checkpoint, whole
    assert [p.name for p in tmp_path.iterdir()] == ["best"]  # and no partial folder left
    monkeypatch.undo()
    save_checkpoint(ck.model, ck.normalizer, dict(ck.config, seed=99), folder)
    assert not (folder / "stale.txt").exists() and load_checkpoint(folder).config["seed"] == 99
    assert [p.name for p in tmp_path.iterdir()] == ["best"]


# ----------------------------------------------------------------------------- tampering


@pytest.mark.parametrize("label, tamper, pattern", [
    ("obs_mode edited", lambda f: _edit_config(f, obs_mode="segmented"),
     r"trained for obs_mode 'oracle', but config\.yaml says 'segmented'"),
    ("residual_scale set to null", lambda f: _edit_config(f, residual_scale=None),
     r"trained for residual_scale 0\.05, but config\.yaml says None"),
    ("another setting edited", lambda f: _edit_config(f, lr_final=0.5), r"config\.yaml does not match its SHA-256"),
    ("statistics of another run", lambda f: shutil.copy(SHIPPED / "ppo_v_formation" / "normalizer.npz", f),
     r"normalizer\.npz does not match its SHA-256"),
    ("manifest edited", lambda f: _edit_manifest(f, obs_mode="features"),
     r"trained for obs_mode 'features', but config\.yaml says 'oracle'"),
    ("hash edited", lambda f: _edit_manifest(f, files={"config.yaml": "0" * 64}), r"config\.yaml does not match"),
    ("normalizer dropped from the manifest", lambda f: _edit_manifest(f, drop="normalizer.npz"),
     r"normalizer\.npz is not listed in manifest\.json"),
    ("weights of another shape (rehashed)", lambda f: (torch.save({"x": torch.zeros(3)}, f / "policy.pt"),
                                                       _rehash(f, "policy.pt")),
     r"policy\.pt does not fit the policy of config\.yaml"),
    ("manifest not JSON", lambda f: (f / MANIFEST).write_text("{"), r"manifest\.json is not valid JSON"),
])
def test_a_tampered_checkpoint_loads_nothing(tmp_path, label, tamper, pattern):
    folder = _copy(tmp_path, "ppo_residual_random_leader")
    tamper(folder)
    with pytest.raises(ConfigError, match=pattern):
        load_checkpoint(folder)


def _edit_config(folder: Path, **changes) -> None:
    cfg = yaml.safe_load((folder / "config.yaml").read_text())
    cfg.update(changes)
    (folder / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))


def _edit_manifest(folder: Path, files=None, drop=None, **trained) -> None:
    manifest = json.loads((folder / MANIFEST).read_text())
    manifest["trained_for"].update(trained)
    manifest["files"].update(files or {})
    if drop:
        del manifest["files"][drop]
    (folder / MANIFEST).write_text(json.dumps(manifest))


@pytest.mark.parametrize("where", ["policy.pt", "normalizer.npz"])
def test_a_pickle_payload_runs_nothing_even_with_its_hash_updated(tmp_path, where):
    folder = _copy(tmp_path)
    marker = tmp_path / "ran.txt"
    if where == "policy.pt":  # a torch file whose data.pkl holds the payload
        torch.save({"weights": _Payload(marker)}, folder / where)
    else:  # an npz whose array is an object array (pickled)
        np.savez(folder / where, norm_obs=np.array([_Payload(marker)], dtype=object))
    _rehash(folder, where)
    with pytest.raises(ConfigError, match=rf"{re.escape(where)} is not a (weights-only torch state dict|plain npz)"):
        load_checkpoint(folder)
    assert not marker.exists()


def test_a_pickle_folder_loads_only_when_trusted_and_converts_to_the_same_policy(tmp_path):
    folder = _pickle_folder(tmp_path)
    marker = tmp_path / "ran.txt"
    with pytest.raises(ConfigError, match=r"stable-baselines3 pickle checkpoint .*--trust-pickle"):
        load_checkpoint(folder)
    with pytest.raises(ConfigError, match=r"pickle checkpoint"):
        make_policy(str(folder), FormationEnv("random_leader"))
    with pytest.warns(PickleCheckpointWarning, match=r"runs any code"):
        old = load_checkpoint(folder, trust_pickle=True)
    with pytest.raises(ConfigError, match="trust_pickle=True"):
        convert_checkpoint(folder)
    new = load_checkpoint(convert_checkpoint(folder, tmp_path / "safe", trust_pickle=True))
    assert (tmp_path / "safe" / "config.yaml").read_bytes() == (folder / "config.yaml").read_bytes()
    obs = _obs()
    np.testing.assert_array_equal(checkpoint_policy(old).act(obs), checkpoint_policy(new).act(obs))
    np.testing.assert_array_equal(new.normalizer.obs_rms.mean, old.normalizer.obs_rms.mean)
    # and a payload inside vecnormalize.pkl does run when trusted: what the warning says
    (folder / "vecnormalize.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.warns(PickleCheckpointWarning), pytest.raises(ConfigError, match="not a VecNormalize save"):
        load_checkpoint(folder, trust_pickle=True)
    assert marker.read_text() == "ran"


def test_cli_refuses_a_pickle_folder_without_trust_pickle(tmp_path, capsys):
    from omniform_env import cli
    from omniform_env.cli import compare, evaluate

    folder = _pickle_folder(tmp_path)
    for module, argv in ((evaluate, ["--policy", str(folder), "--scenario", "random_leader"]),
                         (compare, ["--checkpoint", str(folder)])):
        status = cli.run(module.main, argv + ["--seeds", "1", "--no-plots", "--out", str(tmp_path / "out")])
        err = capsys.readouterr().err.strip()
        assert status == 2 and len(err.splitlines()) == 1 and "--trust-pickle" in err, err
    with pytest.warns(PickleCheckpointWarning):
        status = cli.run(evaluate.main, ["--policy", str(folder), "--scenario", "random_leader", "--seeds", "1",
                                         "--no-plots", "--trust-pickle", "--out", str(tmp_path / "out")])
    assert status == 0 and (tmp_path / "out" / "results.json").is_file()


# ----------------------------------------------------------------------------- shipped policies by name


def test_shipped_policies_by_name(tmp_path, monkeypatch, capsys):
    env = FormationEnv("random_leader")
    by_name = make_policy("ppo_random_leader", env)
    by_path = make_policy(str(SHIPPED / "ppo_random_leader"), env)
    obs = {a: o for a, o in zip(env.possible_agents, _obs())}
    assert all(np.array_equal(by_name(obs)[a], by_path(obs)[a]) for a in obs)
    assert resolve_checkpoint("ppo_v_formation") == SHIPPED / "ppo_v_formation"
    with pytest.raises(FileNotFoundError, match=r"neither a folder nor a shipped policy \(shipped: .*ppo_v_formation"):
        resolve_checkpoint("ppo_nowhere")
    with pytest.raises(ValueError, match=r"unknown policy 'ppo_nowhere' .*ppo_random_leader"):
        make_policy("ppo_nowhere", env)
    from omniform_env.cli import compare

    monkeypatch.chdir(tmp_path)  # not from the clone's root: the name alone finds it
    results = compare.main(["--checkpoint", "ppo_random_leader", "--seeds", "1", "--no-plots", "--out", "c"])
    assert results["ppo"]["summary"]["success_rate"] == 1.0


@pytest.mark.slow
def test_the_wheel_ships_the_policies_and_finds_them_by_name(tmp_path):
    """Build the wheel, unpack it outside the repository, load a shipped policy by name from there."""
    pytest.importorskip("setuptools")
    wheel_dir = tmp_path / "wheel"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            str(ROOT), "-w", str(wheel_dir)], capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = wheel_dir.glob("omniform_env-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    shipped = sorted(shipped_policies())
    for name in shipped:
        for part in ("policy.pt", "config.yaml", "manifest.json", "evaluations.json"):
            assert f"omniform_env/pretrained/{name}/{part}" in names, (name, part)
    assert not [n for n in names if n.endswith((".zip", ".pkl"))]
    for part in ("policy.pt", "marl.json"):                      # the shipped MAPPO policies too
        assert f"omniform_env/pretrained_marl/mappo_random_leader/{part}" in names, part
    assert "omniform_env/configs/ppo.yaml" in names
    if (ROOT / "LICENSE").is_file():
        assert any(n.endswith(".dist-info/licenses/LICENSE") or n.endswith("/LICENSE") for n in names)
    assert wheel.stat().st_size < 3_000_000  # 2.5 MB: the pixel policy's policy.pt is 1.5 MB (1.4 MB zipped)
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = ("import omniform_env, sys; from omniform_env.rl.checkpoints import PRETRAINED_DIR, make_policy;"
            "from omniform_env import FormationEnv; assert omniform_env.__file__.startswith(sys.argv[1]);"
            "make_policy('ppo_random_leader', FormationEnv('random_leader')); print(PRETRAINED_DIR);"
            "from omniform_env.rl import torchrl_marl;"
            "assert torchrl_marl.is_marl_checkpoint(torchrl_marl.SHIPPED / 'mappo_random_leader')")
    env = dict(os.environ, PYTHONPATH=str(site))
    proc = subprocess.run([sys.executable, "-c", code, str(site)], capture_output=True, text=True, cwd=tmp_path,
                          env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == str(site / "omniform_env" / "pretrained")


@pytest.mark.slow
def test_the_conversion_script_converts_a_pickle_folder_that_acts_the_same(tmp_path):
    from baseline_scripts import load_baseline

    (tmp_path / "root").mkdir()
    folder = _pickle_folder(tmp_path / "root")
    script = load_baseline("convert_checkpoints")
    with pytest.raises(SystemExit):
        script.main(["--root", str(folder.parent), "--out", str(tmp_path / "r.json")])  # no --trust-pickle
    assert (folder / "model.zip").is_file()
    report = script.main(["--trust-pickle", "--root", str(folder.parent), "--out", str(tmp_path / "r.json"),
                          "--seeds", "1"])
    assert report["sb3"]["identical"] and not (folder / "model.zip").exists()
    assert (folder / MANIFEST).is_file()
