"""Soak: every scenario in every observation mode, random, wild and reference actions, zero non-finite values.

Marked ``soak`` and bounded: the default run (``python -m pytest``) soaks every cell for a
few hundred oracle steps and a few vision steps (the vision modes run 30-250 steps/s today);
CI runs it again longer with ``OMNIFORM_SOAK_SCALE=10 python -m pytest -m soak`` (.ci/run).
Each cell steps a batch of worlds, resets the finished ones (masked resets), and checks at
every step that observations, rewards, the global state, poses and every number of every
info record are finite.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from omniform_env import FeedbackLinearizationPolicy, FormationBatch
from omniform_env.env.batch import ACTION_BOUND
from omniform_env.sim.scenario import scenario_files
from omniform_env.sim.world import TERMINATION_REASONS

pytestmark = pytest.mark.soak

SCALE = float(os.environ.get("OMNIFORM_SOAK_SCALE", "1"))
STEPS = {"oracle": int(500 * SCALE), "features": int(6 * SCALE), "segmented": int(6 * SCALE)}
WORLDS = {"oracle": 4, "features": 2, "segmented": 2}
DURATION = {"oracle": 8.0, "features": 0.4, "segmented": 0.4}  # [s] short episodes: resets are soaked too


def _actions(kind: str, batch: FormationBatch, policy, obs, rng) -> np.ndarray:
    shape = (batch.num_worlds, batch.num_followers, 2)
    if kind == "reference":
        return policy.act(obs)
    if kind == "random":
        return rng.uniform(-1.0, 1.0, shape)
    # wild: random signs and magnitudes from 1e-3 to 1e300 (applied up to ACTION_BOUND without limits)
    return rng.choice([-1.0, 1.0], shape) * 10.0 ** rng.uniform(-3.0, 300.0, shape)


def _check_finite(batch: FormationBatch, obs, reward, where: str) -> None:
    for name, value in (("observation", obs), ("reward", reward), ("state", batch.state()),
                        ("pose", batch.world.poses), ("time", batch.world.time)):
        bad = ~np.isfinite(value)
        assert not bad.any(), f"{where}: non-finite {name} at {np.argwhere(bad)[:3].tolist()}"
    for k, record in enumerate(batch.infos()):
        for key, value in record.items():
            if key == "termination_reason":
                assert value in TERMINATION_REASONS.values(), f"{where}: info {k} {key}={value!r}"
            else:
                assert np.isfinite(value).all(), f"{where}: info {k} {key}={value!r}"


@pytest.mark.parametrize("actions", ["reference", "random", "wild"])
@pytest.mark.parametrize("obs_mode", ["oracle", "features", "segmented"])
@pytest.mark.parametrize("scenario", sorted(scenario_files()))
def test_soak_every_scenario_mode_and_action_kind(scenario, obs_mode, actions):
    if actions == "reference" and obs_mode == "features" and SCALE < 2:
        pytest.skip("the features reference runs the whole pipeline per follower: soaked at OMNIFORM_SOAK_SCALE >= 2")
    W = WORLDS[obs_mode]
    batch = FormationBatch(scenario, W, obs_mode, duration=DURATION[obs_mode])
    policy = FeedbackLinearizationPolicy(batch)
    rng = np.random.default_rng(0)
    obs = batch.reset(seed=0)
    _check_finite(batch, obs, np.zeros((W, batch.num_followers)), "reset")
    resets = 0
    for t in range(STEPS[obs_mode]):
        obs, reward, _, truncated = batch.step(_actions(actions, batch, policy, obs, rng))
        _check_finite(batch, obs, reward, f"{scenario}/{obs_mode}/{actions} step {t}")
        limit = 1.0 if batch.scenario.actuator_limits else ACTION_BOUND
        assert np.abs(batch.last_action).max() <= limit
        done = truncated | ~batch.world.alive.any(axis=1)
        if done.any():
            obs = batch.reset(mask=done)
            resets += int(done.sum())
            if policy.features is not None:
                policy.reset()
            _check_finite(batch, obs, np.zeros((W, batch.num_followers)), f"reset after step {t}")
    steps_per_episode = batch.scenario.num_steps
    assert resets >= W * math.floor(STEPS[obs_mode] / steps_per_episode)  # every truncation was reset
