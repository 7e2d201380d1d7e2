"""PPO training library, checkpoints, train_ppo.py and compare.py (tiny budgets, for real)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from baseline_scripts import load_baseline  # noqa: E402

from omniform_env import FormationEnv  # noqa: E402
from omniform_env.rl.checkpoints import checkpoint_policy, load_checkpoint, save_checkpoint  # noqa: E402
from omniform_env.rl.config import ConfigError  # noqa: E402
from omniform_env.rl.training import load_train_config

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--total-timesteps", "512", "--num-worlds", "2", "--eval-freq", "0", "--no-progress",
        "--set", "ppo.n_steps=64", "--set", "ppo.batch_size=128", "--set", "ppo.n_epochs=1",
        "--set", "eval.seeds=1", "--set", "scenario_overrides.duration=3.0"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ppo")
    load_baseline("train_ppo").main(TINY + ["--out", str(out), "--seed", "3"])
    return out


def test_config_merges_default_scenario_and_overrides():
    cfg = load_train_config("random_leader", overrides={"ppo": {"learning_rate": 1e-4}, "seed": 9})
    assert cfg["ppo"]["learning_rate"] == 1e-4 and cfg["seed"] == 9
    assert cfg["ppo"]["n_epochs"] == 10  # from the default block
    with pytest.raises(ConfigError, match="ppo.lerning_rate"):
        load_train_config("random_leader", overrides={"ppo": {"lerning_rate": 1e-4}})
    with pytest.raises(ConfigError, match="unknown key rewrd"):
        load_train_config("random_leader", overrides={"scenario_overrides": {"rewrd": {}}})


def test_train_ppo_writes_checkpoints_with_resolved_config(trained):
    for name in ("final", "best"):
        files = {p.name for p in (trained / name).iterdir()}
        assert files == {"policy.pt", "normalizer.npz", "config.yaml", "manifest.json"}  # no pickle
        assert not any(p.name.startswith(".") for p in trained.iterdir())  # no partial write left behind
    cfg = yaml.safe_load((trained / "final" / "config.yaml").read_text())
    assert cfg["seed"] == 3 and cfg["total_timesteps"] == 512
    # the flag's override is merged into the random_leader block's scenario overrides
    assert cfg["scenario_overrides"] == {"reward": {"precision_bonus": 1.0, "error_scale": 1e-4}, "duration": 3.0}
    assert cfg["checkpoint"]["timesteps"] >= 512
    history = json.loads((trained / "evaluations.json").read_text())
    assert history["reference"]["success_rate"] == 1.0
    assert history["evaluations"][-1]["timesteps"] == cfg["checkpoint"]["timesteps"]


def test_checkpoint_loads_back_bit_identically(trained, tmp_path):
    """save_checkpoint then load_checkpoint of another folder: the same weights, normaliser and actions."""
    ck = load_checkpoint(trained)
    copy = save_checkpoint(ck.model, ck.normalizer, ck.config, tmp_path / "copy")
    assert {p.name for p in copy.iterdir()} == {"policy.pt", "normalizer.npz", "config.yaml", "manifest.json"}
    again = load_checkpoint(copy)
    assert again.folder == copy and again.folder != ck.folder
    a_state, b_state = ck.model.policy.state_dict(), again.model.policy.state_dict()
    assert a_state.keys() == b_state.keys()
    for name in a_state:
        assert torch.equal(a_state[name], b_state[name]), name
    np.testing.assert_array_equal(ck.normalizer.obs_rms.mean, again.normalizer.obs_rms.mean)
    np.testing.assert_array_equal(ck.normalizer.obs_rms.var, again.normalizer.obs_rms.var)
    assert again.config["seed"] == 3 and again.config["ppo"] == ck.config["ppo"]
    obs = FormationEnv("random_leader").batch.reset(seed=0)[0]
    a, b = checkpoint_policy(ck).act(obs), checkpoint_policy(again).act(obs)
    assert a.shape == (2, 2)
    np.testing.assert_array_equal(a, b)
    # and the round trip is not vacuous: another training run's policy acts differently
    other = load_checkpoint(ROOT / "baselines" / "pretrained" / "ppo_random_leader")
    assert not np.array_equal(checkpoint_policy(other).act(obs), a)


def test_training_is_reproducible_from_its_seed(trained, tmp_path):
    load_baseline("train_ppo").main(TINY + ["--out", str(tmp_path), "--seed", "3"])
    a = load_checkpoint(trained).model.policy.state_dict()
    b = load_checkpoint(tmp_path).model.policy.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_compare_runs_side_by_side(trained, tmp_path):
    results = load_baseline("compare").main(["--checkpoint", str(trained), "--seeds", "2", "--out", str(tmp_path)])
    assert set(results) == {"reference", "ppo"}
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["policies"]["reference"]["summary"]["success_rate"] == 1.0
    assert [ep["seed"] for ep in saved["policies"]["ppo"]["episodes"]] == [0, 1]
    assert saved["config"]["checkpoint_config"]["seed"] == 3
    if importlib.util.find_spec("matplotlib") is not None:
        assert {"trajectories.png", "image_error.png", "commands.png"} <= {p.name for p in tmp_path.iterdir()}


def test_compare_takes_several_checkpoints_and_named_policies(trained, tmp_path):
    """Each checkpoint is a column named by kind and folder, each --also policy one more, all on the same seeds."""
    compare_main = load_baseline("compare").main
    results = compare_main(["--checkpoint", str(trained), "ppo_random_leader", "--also", "filtered_reference",
                            "--seeds", "1", "--transient", "0", "--no-plots", "--out", str(tmp_path)])
    first = f"ppo:{Path(load_checkpoint(trained).folder).name}"          # a run folder's checkpoint: final/
    labels = {"reference", "filtered_reference", first, "ppo:ppo_random_leader"}
    assert set(results) == labels
    saved = json.loads((tmp_path / "results.json").read_text())
    assert set(saved["ratios_image_error_after_transient"]) == labels - {"reference"}
    assert saved["ratio_image_error_after_transient"] == saved["ratios_image_error_after_transient"][first]
    assert [c["label"] for c in saved["config"]["checkpoints"]] == [first, "ppo:ppo_random_leader"]
    assert all(r["episodes"][0]["seed"] == 0 for r in saved["policies"].values())
    # every column paired by seed and follower with the reference and the filtered reference
    paired = saved["paired_differences_image_error_after_transient"]
    assert set(paired) == labels - {"reference"} and set(paired[first]) == {"reference", "filtered_reference"}
    ref, filt = (saved["policies"][k]["episodes"][0]["image_error_after_transient"]
                 for k in ("reference", "filtered_reference"))
    assert paired["filtered_reference"]["reference"]["n"] == len(ref) == 2
    assert paired["filtered_reference"]["reference"]["mean"] == pytest.approx(np.mean(np.subtract(filt, ref)))
    with pytest.raises(SystemExit):  # the same folder twice: one column name
        compare_main(["--checkpoint", str(trained), str(trained), "--seeds", "1", "--no-plots", "--overwrite",
                      "--out", str(tmp_path)])


@pytest.mark.parametrize("name, residual", [("ppo_random_leader", None), ("ppo_residual_random_leader", 0.05)])
def test_pretrained_policy_is_small_and_loads(name, residual):
    folder = ROOT / "baselines" / "pretrained" / name
    assert (folder / "manifest.json").is_file() and (folder / "config.yaml").is_file()
    assert not (folder / "model.zip").exists() and not (folder / "vecnormalize.pkl").exists()
    assert sum(p.stat().st_size for p in folder.iterdir()) < 2_000_000
    ck = load_checkpoint(folder)
    assert ck.config.get("residual_scale") == residual
    obs = FormationEnv("random_leader").batch.reset(seed=0)[0]
    assert np.isfinite(checkpoint_policy(ck).act(obs)).all()


def test_residual_checkpoint_policy_adds_the_reference(tmp_path):
    """A residual checkpoint acts as eq. (13) + scale * PPO, in the environment it runs in."""
    out = tmp_path / "residual"
    load_baseline("train_ppo").main(TINY + ["--out", str(out), "--set", "residual_scale=0.05"])
    ck = load_checkpoint(out)
    assert ck.config["residual_scale"] == 0.05
    env = FormationEnv("random_leader")
    obs = env.batch.reset(seed=0)[0]
    policy = checkpoint_policy(ck, env=env)
    plain = checkpoint_policy(ck, env=env)
    plain.reference, plain.residual_scale = None, None  # the bare PPO output
    from omniform_env.policies import FeedbackLinearizationPolicy

    expected = FeedbackLinearizationPolicy(env).act(obs) + 0.05 * plain.act(obs)
    np.testing.assert_allclose(policy.act(obs), expected, atol=1e-6)
    with pytest.raises(ConfigError, match="residual_scale"):
        load_train_config("random_leader", overrides={"residual_scale": 0})


def test_periodic_evaluation_is_logged_beside_the_reference():
    """PeriodicEvaluation.record writes eval/* to the model's logger (TensorBoard when configured)."""
    from omniform_env.rl.training import PeriodicEvaluation

    class Logger:
        def __init__(self):
            self.records, self.dumps = {}, []

        def record(self, key, value):
            self.records[key] = value

        def dump(self, step):
            self.dumps.append(step)

    class Model:
        num_timesteps = 1234
        _logger = Logger()

    evaluation = PeriodicEvaluation.__new__(PeriodicEvaluation)  # no reference run: only the logging is under test
    evaluation.model = Model()
    evaluation.reference = {"image_error_after_transient": 2e-4, "success_rate": 1.0}
    evaluation.record({"image_error_after_transient": 1e-4, "world_error_after_transient": 0.5, "success_rate": 0.5,
                       "terminations": 1, "ratio_to_reference": 0.5, "timesteps": 1234}, dump=True)
    assert Model._logger.records == {
        "eval/image_error_after_transient": 1e-4, "eval/world_error_after_transient": 0.5, "eval/success_rate": 0.5,
        "eval/terminations": 1.0, "eval/ratio_to_reference": 0.5,
        "eval/reference_image_error_after_transient": 2e-4, "eval/reference_success_rate": 1.0}
    assert Model._logger.dumps == [1234]


def test_tensorboard_logs_training_and_the_periodic_evaluation(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "tb"
    args = [a if a != "0" else "256" for a in TINY]  # --eval-freq 256: at 256 and 512 steps (the end)
    load_baseline("train_ppo").main(args + ["--out", str(out), "--tensorboard", "--set", "eval.transient=1.0"])
    (run,) = [p for p in (out / "tensorboard").iterdir() if p.is_dir()]
    events = EventAccumulator(str(run))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"eval/image_error_after_transient", "eval/success_rate", "eval/ratio_to_reference",
            "eval/reference_image_error_after_transient", "train/loss"} <= tags
    history = json.loads((out / "evaluations.json").read_text())
    logged = [e.value for e in events.Scalars("eval/image_error_after_transient")]
    assert [e["timesteps"] for e in history["evaluations"]] == [256, 512]  # the end is not evaluated twice
    assert [e.step for e in events.Scalars("eval/success_rate")][-1] == 512 and len(logged) == 2
    assert logged == pytest.approx([e["image_error_after_transient"] for e in history["evaluations"]], rel=1e-6)
