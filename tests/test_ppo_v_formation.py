"""The `v_formation` PPO recipe and its shipped policy (baselines/pretrained/ppo_v_formation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from omniform_env.env.batch import FormationBatch  # noqa: E402
from omniform_env.rl.checkpoints import checkpoint_policy, load_checkpoint  # noqa: E402
from omniform_env.rl.config import load_train_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PRETRAINED = ROOT / "baselines" / "pretrained"
LIMITS = {"actuators": {"limits": True, "v_max": 1.5, "omega_max": 1.5}}


def test_v_formation_block_trains_around_the_paper_schedule_with_limits():
    cfg = load_train_config("v_formation")
    sc = cfg["scenario_overrides"]
    assert cfg["scenario"] == "v_formation"
    assert sc["actuators"] == LIMITS["actuators"]
    # random schedules that contain the paper's (v, omega) = (0.5, 0) and (0.5, 0.1)
    rs = sc["random_schedule"]
    assert rs["v"][0] < 0.5 < rs["v"][1] and rs["omega"][0] < 0.0 and rs["omega"][1] > 0.1
    # the followers start near their own slots (not swapped, as in the evaluation)
    assert all("init" not in f for f in sc["followers"])
    assert cfg["total_timesteps"] == 12_000_000 and cfg["lr_final"] == 1e-6
    # the other blocks are untouched by this one
    assert load_train_config("random_leader")["scenario_overrides"] == {
        "reward": {"precision_bonus": 1.0, "error_scale": 1e-4}}


def _steady_error(folder: Path, t_end: float = 40.0) -> np.ndarray:
    """|image error| of both followers at ``t_end`` on v_formation with limits 1.5 (deterministic policy)."""
    batch = FormationBatch("v_formation", 1, **LIMITS)
    policy = checkpoint_policy(load_checkpoint(folder))
    obs = batch.reset(seed=0)
    for _ in range(round(t_end / batch.scenario.dt)):
        obs, *_ = batch.step(policy.act(obs))
    return np.linalg.norm(batch.image_error()[0], axis=-1)


def test_shipped_v_formation_policy_lowers_the_bias_floor():
    """On the constant circle (t = 40 s) the random_leader policy sits at 4.7-5.2e-5, the v_formation one at 5-9e-6.

    Both are deterministic runs of a noiseless scenario; the floor is the policy's feed-forward offset
    divided by its loop gain (docs/learned_v_formation.md), which the new recipe lowers about 7-fold.
    """
    old = _steady_error(PRETRAINED / "ppo_random_leader")
    new = _steady_error(PRETRAINED / "ppo_v_formation")
    assert old.min() > 4e-5
    assert new.max() < 1.2e-5 and new.mean() < 0.25 * old.mean()
