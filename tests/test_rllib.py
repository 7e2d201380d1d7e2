"""The optional RLlib route: training and evaluating its checkpoints.

The tests that run RLlib skip unless ray[rllib] is importable (it lives in its own
environment: baselines/train_rllib.py); the checkpoint detection and the policy glue
are tested here without ray, on a stand-in RLModule.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import yaml
from baseline_scripts import load_baseline

from omniform_env import FormationEnv
from omniform_env.extras import MissingExtra
from omniform_env.rl.checkpoints import RLLIB_MODULE_PATH, RLlibPolicy, is_rllib_checkpoint, load_any_checkpoint

HAS_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(not HAS_RAY, reason="ray[rllib] is not installed (its own environment)")


class _FakeDist:
    def __init__(self, logits, deterministic=False):
        self.logits, self.deterministic = logits, deterministic

    @classmethod
    def from_logits(cls, logits):
        return cls(logits)

    def to_deterministic(self):
        return _FakeDist(self.logits, True)

    def sample(self):
        mean = self.logits[:, :2]
        return mean if self.deterministic else mean + 100.0


class _FakeModule:
    """forward_inference of RLlib's PPO module on a Box action: (mean, log_std) as action_dist_inputs."""

    def forward_inference(self, batch):
        import torch

        obs = batch["obs"]
        assert obs.dtype == torch.float32 and obs.ndim == 2
        return {"action_dist_inputs": torch.cat([obs[:, :2] * 2.0, torch.zeros_like(obs[:, :2])], dim=1)}

    def get_inference_action_dist_cls(self):
        return _FakeDist


def test_rllib_policy_takes_the_deterministic_action_clipped_to_the_box():
    pytest.importorskip("torch")
    env = FormationEnv("random_leader")
    obs, _ = env.reset(seed=0)
    policy = RLlibPolicy(_FakeModule())
    actions = policy(obs)
    for agent in env.agents:
        expected = np.clip(2.0 * obs[agent][:2], -1.0, 1.0)
        np.testing.assert_allclose(actions[agent], expected, rtol=1e-6)
    assert np.abs(RLlibPolicy(_FakeModule(), deterministic=False).act(obs["follower_0"])).max() == 1.0
    env.step(actions)  # the harness can run it


def test_rllib_checkpoints_are_told_apart_from_ppo_ones(tmp_path):
    run = tmp_path / "run"
    (run / "checkpoint" / "learner_group" / "learner" / "rl_module" / "shared").mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump({"framework": "rllib", "checkpoint": "checkpoint",
                                                      "policy_id": "shared", "scenario": "random_leader"}))
    assert is_rllib_checkpoint(run) and is_rllib_checkpoint(run / "checkpoint")
    assert not is_rllib_checkpoint(tmp_path) and tuple(RLLIB_MODULE_PATH) == ("learner_group", "learner", "rl_module")
    if not HAS_RAY:
        with pytest.raises(MissingExtra, match=r"pip install 'omniform_env\[rllib\]'"):
            load_any_checkpoint(run)
    (run / "config.yaml").write_text(yaml.safe_dump({"framework": "rllib", "scenario": "random_leader",
                                                      "policy_id": "other"}))
    with pytest.raises(FileNotFoundError, match="no RLModule of policy 'other'"):
        load_any_checkpoint(run)


@needs_ray
def test_rllib_env_ends_mixed_episodes():
    env = load_baseline("train_rllib").make_rllib_env(
        {"scenario": "random_leader", "scenario_overrides": {"termination": {"collision": False}}})
    env.reset(seed=1)
    for _ in range(200):
        obs, rew, term, trunc, infos = env.step({"follower_0": np.array([-1.0, 0.0], np.float32),
                                                 "follower_1": np.zeros(2, np.float32)})
        if term["__all__"] or trunc["__all__"]:
            break
    assert term["follower_0"] and trunc["follower_1"] and trunc["__all__"]


@needs_ray
def test_train_rllib_then_evaluate_and_compare_its_checkpoint(tmp_path):
    path = load_baseline("train_rllib").main(["--iterations", "1", "--train-batch-size", "400", "--minibatch-size",
                                              "100", "--num-epochs", "1", "--out", str(tmp_path), "--set",
                                              "duration=2.0"])
    assert path.exists() and yaml.safe_load((tmp_path / "config.yaml").read_text())["framework"] == "rllib"
    results = load_baseline("evaluate").main(["--policy", str(tmp_path), "--scenario", "random_leader", "--seeds", "1",
                                              "--set", "duration=2.0", "--no-plots", "--trust-pickle", "--out",
                                              str(tmp_path / "ev")])
    assert results["summary"]["episodes"] == 1
    compared = load_baseline("compare").main(["--checkpoint", str(tmp_path), "--seeds", "1", "--no-plots",
                                              "--trust-pickle", "--out", str(tmp_path / "cmp")])
    assert set(compared) == {"reference", "rllib"}
