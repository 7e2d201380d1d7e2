"""Named training recipes of configs/ppo.yaml: a block's `scenario:` key, `train --recipe NAME`."""

from __future__ import annotations

import json

import pytest
import yaml

pytest.importorskip("stable_baselines3")

from omniform_env.rl.config import ConfigError, load_train_config, train_recipes  # noqa: E402


def _config(tmp_path, blocks: dict):
    path = tmp_path / "ppo.yaml"
    path.write_text(yaml.safe_dump(dict({"default": {"num_worlds": 4, "total_timesteps": 100, "seed": 0}}, **blocks)))
    return path


def test_shipped_recipes_name_their_scenario():
    recipes = train_recipes()
    assert recipes["random_leader"] == "random_leader"
    for name in ("random_leader_segmented", "random_leader_segmented_residual", "random_leader_features",
                 "random_leader_segmented_finetune", "random_leader_segmented_residual_lownoise"):
        assert recipes[name] == "random_leader", name
    cfg = load_train_config(recipe="random_leader_segmented_residual")
    assert (cfg["scenario"], cfg["obs_mode"], cfg["residual_scale"], cfg["recipe"]) == \
        ("random_leader", "segmented", 0.05, "random_leader_segmented_residual")
    assert cfg["ppo"]["n_epochs"] == 10 and cfg["ppo"]["n_steps"] == 64  # default merged under the recipe
    assert cfg["scenario_overrides"]["reward"]["error_scale"] == 2.0e-3


def test_scenario_selection_is_unchanged(tmp_path):
    """--scenario X: the block named X over default, as before recipes; no block: default alone."""
    cfg = load_train_config("random_leader")
    assert cfg["scenario"] == "random_leader" and cfg["total_timesteps"] == 8_000_000 and cfg["obs_mode"] is None
    assert cfg["recipe"] == "random_leader"
    bare = load_train_config("v_formation", _config(tmp_path, {}))
    assert bare["scenario"] == "v_formation" and "recipe" not in bare and bare["num_worlds"] == 4


def test_recipe_block_scenario_key(tmp_path):
    path = _config(tmp_path, {"fast_column": {"scenario": "column", "num_worlds": 2},
                              "v_formation": {"total_timesteps": 7}})
    cfg = load_train_config(recipe="fast_column", path=path)
    assert (cfg["scenario"], cfg["num_worlds"], cfg["total_timesteps"], cfg["recipe"]) == ("column", 2, 100,
                                                                                          "fast_column")
    assert load_train_config(recipe="v_formation", path=path)["scenario"] == "v_formation"  # default: its name
    # a scenario beside the recipe replaces the recipe's
    assert load_train_config("v_formation", path, recipe="fast_column")["scenario"] == "v_formation"
    # a recipe block is not picked by --scenario with its name: it trains another scenario
    with pytest.raises(ConfigError, match="'fast_column' block is a recipe for scenario 'column'.*--recipe"):
        load_train_config("fast_column", path)


def test_bad_recipes_are_named(tmp_path):
    with pytest.raises(ConfigError, match="unknown recipe 'random_leadr'.*random_leader_segmented"):
        load_train_config(recipe="random_leadr")
    path = _config(tmp_path, {"typo": {"scenario": "column", "num_wrlds": 2}, "good": {"scenario": "column"}})
    with pytest.raises(ConfigError, match="unknown key num_wrlds"):
        load_train_config(recipe="typo", path=path)
    assert load_train_config(recipe="good", path=path)["scenario"] == "column"
    # a block's scenario is checked whenever the file is read, not only when that recipe is used
    for blocks, pattern in (({"bad": {"scenario": 3}}, "bad.scenario must be a scenario name"),
                            ({"nowhere": {"scenario": "no_such_scenario"}},
                             "the 'nowhere' block trains on unknown scenario 'no_such_scenario'")):
        path = _config(tmp_path, dict(blocks, good={"scenario": "column"}))
        with pytest.raises(ConfigError, match=pattern):
            load_train_config(recipe="good", path=path)


def test_train_cli_takes_a_recipe(tmp_path, monkeypatch):
    """`train --recipe NAME` resolves that block (the run itself is stubbed: the smoke run is in test_extractors)."""
    from omniform_env.cli import train as cli
    from omniform_env.rl import training

    seen = {}
    monkeypatch.setattr(training, "train",
                        lambda cfg, out, progress=True, trust_pickle=False: seen.setdefault("cfg", cfg) and out)
    cli.main(["--recipe", "random_leader_segmented", "--out", str(tmp_path), "--total-timesteps", "64"])
    assert seen["cfg"]["obs_mode"] == "segmented" and seen["cfg"]["total_timesteps"] == 64
    seen.clear()
    cli.main(["--out", str(tmp_path)])  # no flag: random_leader, as before
    assert seen["cfg"]["scenario"] == "random_leader" and seen["cfg"]["obs_mode"] is None
    with pytest.raises(ConfigError, match="unknown recipe 'nope'"):
        cli.main(["--recipe", "nope", "--out", str(tmp_path)])


def test_init_from_starts_from_a_checkpoint(tmp_path):
    """init_from: the policy parameters and VecNormalize statistics of a checkpoint, refused on another architecture."""
    import torch

    from omniform_env.rl.checkpoints import load_checkpoint
    from omniform_env.rl.training import build_model, make_training_env, warm_start

    shipped = "baselines/pretrained/ppo_random_leader"
    cfg = load_train_config(recipe="random_leader_segmented", overrides={"num_worlds": 1, "init_from": shipped})
    venv = make_training_env(cfg)
    model = build_model(cfg, venv)
    warm_start(model, venv, cfg["init_from"])
    ck = load_checkpoint(shipped)
    src, dst = ck.model.policy.state_dict(), model.policy.state_dict()
    assert all(torch.equal(src[k], dst[k]) for k in src)
    assert (venv.obs_rms.mean == ck.normalizer.obs_rms.mean).all() and venv.obs_rms is not ck.normalizer.obs_rms
    wide = load_train_config(recipe="random_leader_segmented", overrides={"num_worlds": 1,
                                                                          "policy": {"net_arch": [32, 32]}})
    venv2 = make_training_env(wide)
    with pytest.raises(ConfigError, match="init_from .*no parameter"):
        warm_start(build_model(wide, venv2), venv2, shipped)
    with pytest.raises(ConfigError, match="init_from must be a checkpoint folder"):
        load_train_config(overrides={"init_from": 3})


@pytest.mark.parametrize("name, recipe, mode", [
    ("ppo_random_leader_segmented", "random_leader_segmented", "segmented"),
    ("ppo_residual_random_leader_segmented", "random_leader_segmented_residual", "segmented"),
    ("ppo_residual_lownoise_random_leader_segmented", "random_leader_segmented_residual_lownoise", "segmented"),
    ("ppo_finetune_random_leader_segmented", "random_leader_segmented_finetune", "segmented"),
    ("ppo_random_leader_features", "random_leader_features", "features"),
    ("ppo_filtered_random_leader_segmented", "random_leader_segmented_filtered", "segmented"),
    ("ppo_lstm_random_leader_segmented", "random_leader_segmented_lstm", "segmented"),
    ("ppo_filtered_residual_random_leader_segmented", "random_leader_segmented_filtered_residual", "segmented"),
    ("ppo_image_cnn_random_leader", "random_leader_image_cnn", "image"),
    ("ppo_estimator_random_leader_features", "random_leader_features_estimator", "features"),
])
def test_shipped_vision_policies_load_and_match_their_recipe(name, recipe, mode):
    """Each shipped vision checkpoint: its config is its recipe's (as the recipe reads today), and it acts."""
    from pathlib import Path

    import numpy as np

    from omniform_env import FormationEnv
    from omniform_env.rl.checkpoints import checkpoint_policy, load_checkpoint

    folder = Path(__file__).resolve().parents[1] / "baselines" / "pretrained" / name
    ck = load_checkpoint(folder)
    saved = {k: v for k, v in ck.config.items() if k != "checkpoint"}
    assert saved == load_train_config(recipe=recipe)
    # the run stopped on its step budget (a shipped best/ is an earlier checkpoint of that run)
    evaluations = json.loads((folder / "evaluations.json").read_text())["evaluations"]
    assert max(ck.model.num_timesteps, evaluations[-1]["timesteps"]) >= saved["total_timesteps"]
    sensor = (saved["scenario_overrides"] or {}).get("sensor")     # the image recipe's image size
    env = FormationEnv("random_leader", obs_mode=mode, **({"sensor": sensor} if sensor else {}))
    obs = env.batch.reset(seed=100)
    obs = {key: value[0] for key, value in obs.items()} if isinstance(obs, dict) else obs[0]  # image: a Dict
    actions = checkpoint_policy(ck, env=env).act(obs)
    assert actions.shape == (2, 2) and np.isfinite(actions).all()
