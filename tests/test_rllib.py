"""Optional RLlib route: skipped unless ray[rllib] is importable (it lives in its own environment)."""

from __future__ import annotations


import numpy as np
import pytest

pytest.importorskip("ray.rllib")

from baseline_scripts import load_baseline  # noqa: E402



def test_rllib_env_ends_mixed_episodes():
    env = load_baseline("train_rllib").make_rllib_env({"scenario": "random_leader", "scenario_overrides": {"termination": {"collision": False}}})
    env.reset(seed=1)
    for _ in range(200):
        obs, rew, term, trunc, infos = env.step({"follower_0": np.array([-1.0, 0.0], np.float32),
                                                 "follower_1": np.zeros(2, np.float32)})
        if term["__all__"] or trunc["__all__"]:
            break
    assert term["follower_0"] and trunc["follower_1"] and trunc["__all__"]


def test_train_rllib_smoke(tmp_path):
    path = load_baseline("train_rllib").main(["--iterations", "1", "--train-batch-size", "400", "--minibatch-size", "100",
                           "--num-epochs", "1", "--out", str(tmp_path), "--set", "duration=2.0"])
    assert path.exists() and (tmp_path / "config.yaml").is_file()
