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
