"""PPO on camera images: SB3's CnnPolicy on the image Box, MultiInputPolicy on the image + header Dict (tiny
budgets)."""

import gymnasium
import numpy as np
import pytest

import omniform_env  # noqa: F401  (registers the ids)

pytest.importorskip("stable_baselines3")


@pytest.mark.parametrize("header, policy", [(0, "CnnPolicy"), (1, "MultiInputPolicy")])
def test_ppo_learns_from_images_smoke(header, policy, tmp_path):
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    env = gymnasium.make("omniform_env/RandomLeader-v0", view="centralised", obs_mode="image",
                         sensor={"image_size": 64, "image_header": header})
    model = PPO(policy, env, n_steps=32, batch_size=16, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"features_extractor_kwargs": {"features_dim": 32}} if policy == "CnnPolicy" else None)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=64)
    changed = sum(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    assert changed > 0                                                       # the CNN was trained
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (4,) and np.all(np.isfinite(action))
    model.save(tmp_path / "ppo_images")
    assert (tmp_path / "ppo_images.zip").exists()


def test_an_image_recipe_trains_saves_loads_and_compares_against_zero_actions(tmp_path):
    """obs_mode image through the project's own path: MultiInputPolicy in `train`, the zero-action baseline where
    eq. (13) cannot read the observations, a checkpoint that loads without pickle, and `compare` against zero."""
    import json

    import torch

    from omniform_env.cli import compare
    from omniform_env.rl.checkpoints import checkpoint_policy, load_checkpoint
    from omniform_env.rl.config import load_train_config
    from omniform_env.rl.training import train

    cfg = load_train_config(recipe="random_leader_image_cnn", overrides={
        "num_worlds": 1, "total_timesteps": 16, "max_minutes": None, "lr_final": None,
        "ppo": {"n_steps": 16, "batch_size": 16, "n_epochs": 1}, "eval": {"freq": 0, "seeds": 1}})
    final = train(cfg, tmp_path / "run", progress=False, log=lambda _: None)
    history = json.loads((tmp_path / "run" / "evaluations.json").read_text())
    assert history["reference_policy"] == "zero"                    # eq. (13) reads no images
    ck = load_checkpoint(final)
    assert type(ck.model.policy.features_extractor).__name__ == "CombinedExtractor"
    shared = ck.model.policy.features_extractor.extractors["image"].cnn[0].weight
    saved = torch.load(final / "policy.pt", weights_only=True)       # the shared extractor is stored once
    names = [k for k in saved if k.endswith("extractors.image.cnn.0.weight")]
    assert len(names) == 3 and len({saved[k].data_ptr() for k in names}) == 1
    assert torch.equal(saved[names[0]], shared)
    from omniform_env import FormationEnv

    env = FormationEnv("random_leader", obs_mode="image", sensor={"image_size": 64})
    obs, _ = env.reset(seed=100)
    actions = checkpoint_policy(ck, env=env)(obs)
    assert set(actions) == set(obs) and all(a.shape == (2,) and np.isfinite(a).all() for a in actions.values())
    results = compare.main(["--checkpoint", str(final), "--seeds", "1", "--seed-start", "100", "--no-plots",
                            "--out", str(tmp_path / "compare")])
    assert set(results) == {"zero", "ppo"}
    saved_results = json.loads((tmp_path / "compare" / "results.json").read_text())
    assert saved_results["config"]["baseline"] == "zero"
    assert set(saved_results["paired_differences_image_error_after_transient"]["ppo"]) == {"zero"}
