"""Behaviour cloning of the reference before PPO (omniform_env/rl/cloning.py, the `cloning` block)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402

from omniform_env.policies import FeedbackLinearizationPolicy  # noqa: E402
from omniform_env.rl.cloning import actor_mean, clone_reference  # noqa: E402
from omniform_env.rl.config import ConfigError, load_train_config  # noqa: E402
from omniform_env.rl.training import build_model, make_training_env  # noqa: E402
from omniform_env.rl.vec_env import make_sb3_vec_env  # noqa: E402

SMALL = {"num_worlds": 2, "normalize": {"obs": False}, "ppo": {"n_steps": 32, "batch_size": 64},
         "cloning": {"timesteps": 1536, "epochs": 8, "batch_size": 64, "learning_rate": 3e-3, "dagger_from": 1.0}}


def _model(overrides=SMALL):
    cfg = load_train_config("random_leader", overrides=overrides)
    return cfg, build_model(cfg, make_training_env(cfg))


def _mse_to_reference(model, seed=5, steps=40):
    """Mean squared gap between the actor's mean and eq. (13) on reference-driven observations never trained on."""
    venv = make_sb3_vec_env("random_leader", 2)
    reference = FeedbackLinearizationPolicy(venv.batch)
    obs, gaps = venv.reset(seed=seed), []
    for _ in range(steps):
        target = reference.act(obs)
        with torch.no_grad():
            gaps.append(((actor_mean(model.policy, torch.as_tensor(obs)).numpy() - target) ** 2).mean())
        obs, *_ = venv.step(target)
    return float(np.mean(gaps))


@pytest.mark.slow
def test_cloning_moves_the_actor_to_the_reference_and_is_seeded():
    cfg, model = _model()
    before = _mse_to_reference(model)
    history = clone_reference(model, cfg, log=lambda s: None)
    after = _mse_to_reference(model)
    assert history["timesteps"] == 1536 and len(history["rounds"]) == 12  # 2 worlds x 2 followers x 32 steps
    assert not any(r["learner_acts"] for r in history["rounds"])
    assert after < 0.2 * before, (before, after)  # 0.035 -> 0.0034 when written
    # the same config clones the same weights, bit for bit
    cfg2, twin = _model()
    clone_reference(twin, cfg2, log=lambda s: None)
    a, b = model.policy.state_dict(), twin.policy.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    # the critic and the exploration noise are left to PPO
    _, fresh = _model()
    f = fresh.policy.state_dict()
    assert torch.equal(a["log_std"], f["log_std"]) and torch.equal(a["value_net.weight"], f["value_net.weight"])


def test_dagger_rounds_let_the_learner_act():
    """After the dagger_from share of the rounds the learner's action drives the worlds (the reference labels)."""
    cfg, model = _model(dict(SMALL, cloning={"timesteps": 512, "epochs": 1, "dagger_from": 0.25}))
    history = clone_reference(model, cfg, log=lambda s: None)
    assert [r["learner_acts"] for r in history["rounds"]] == [False] + [True] * 3


@pytest.mark.parametrize("cloning, message", [
    ({"timestep": 10}, "unknown key cloning.timestep"),
    ({"timesteps": -1}, "cloning.timesteps must be an integer >= 0"),
    ({"epochs": 0}, "cloning.epochs must be an integer >= 1"),
    ({"learning_rate": 0}, "cloning.learning_rate must be a positive number"),
    ({"dagger_from": 1.5}, r"cloning.dagger_from must be a number in \[0, 1\]"),
])
def test_bad_cloning_block_is_named(cloning, message):
    with pytest.raises(ConfigError, match=message):
        load_train_config("random_leader", overrides={"cloning": cloning})


def test_cloning_a_residual_is_refused():
    with pytest.raises(ConfigError, match="cloning with residual_scale"):
        load_train_config("random_leader", overrides={"cloning": {"timesteps": 10}, "residual_scale": 0.05})
