"""Soak: every scenario in every observation mode, under every kind of action, zero non-finite values.

Marked ``soak`` and bounded: the default run (``python -m pytest``) soaks every cell for a
few hundred oracle steps and a few vision steps; CI runs it again longer
(``OMNIFORM_SOAK_SCALE=5 python -m pytest -m soak``, .ci/run). Two knobs lengthen it:
``OMNIFORM_SOAK_SCALE`` multiplies the steps, ``OMNIFORM_SOAK_WORLDS`` the worlds per
batch; ``OMNIFORM_SOAK_REPORT=path.json`` adds each cell's follower-steps, resets and
non-finite count to that file (docs/reliability.md gives the long run's command and result).

Each cell steps a batch of worlds, resets the finished ones (masked resets), and counts at
every step the non-finite numbers in observations, rewards, the global state, poses, time
and every number of every info record; a cell passes with zero.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from omniform_env import FeedbackLinearizationPolicy, FormationBatch
from omniform_env.env.batch import ACTION_BOUND
from omniform_env.sim.scenario import scenario_files
from omniform_env.sim.world import TERMINATION_REASONS

pytestmark = pytest.mark.soak

SCALE = float(os.environ.get("OMNIFORM_SOAK_SCALE", "1"))
WORLD_SCALE = float(os.environ.get("OMNIFORM_SOAK_WORLDS", "1"))
REPORT = os.environ.get("OMNIFORM_SOAK_REPORT")
MODES = ("oracle", "features", "segmented", "image", "image_segmented")
STEPS = {"oracle": 500, "features": 6, "segmented": 6, "image": 3, "image_segmented": 3}
WORLDS = {"oracle": 4, "features": 2, "segmented": 2, "image": 1, "image_segmented": 1}
DURATION = {"oracle": 8.0, "features": 0.4, "segmented": 0.4, "image": 0.2, "image_segmented": 0.2}  # [s]: resets too
KINDS = ("reference", "random", "large", "edge", "wild")
EDGE_VALUES = np.array([0.0, 1.0, ACTION_BOUND, ACTION_BOUND * (1 + 1e-12), 1e3, 5e-324, 1e-300, 1e308,
                        np.finfo(np.float64).max])
"""Edge-value actions: zero, the unit box, the clip bound and just past it, subnormal, tiny, huge."""


def _actions(kind: str, batch: FormationBatch, policy, obs, rng) -> np.ndarray:
    shape = (batch.num_worlds, batch.num_followers, 2)
    if kind == "reference":
        return policy.act(obs)
    if kind == "random":
        return rng.uniform(-1.0, 1.0, shape)
    if kind == "large":  # uniform up to +-1e3: what drives a lost tracker's prediction furthest
        return rng.uniform(-1e3, 1e3, shape)
    if kind == "edge":
        return rng.choice([-1.0, 1.0], shape) * rng.choice(EDGE_VALUES, shape)
    # wild: random signs and magnitudes from 1e-3 to 1e300 (applied up to ACTION_BOUND without limits)
    return rng.choice([-1.0, 1.0], shape) * 10.0 ** rng.uniform(-3.0, 300.0, shape)


def _non_finite(batch: FormationBatch, obs, reward) -> tuple[int, str]:
    """The count of non-finite numbers this step, and where the first one is."""
    count, first = 0, ""
    parts = [("reward", reward), ("state", batch.state()), ("pose", batch.world.poses), ("time", batch.world.time)]
    parts += [(f"observation {k}", v) for k, v in obs.items()] if isinstance(obs, dict) else [("observation", obs)]
    for name, value in parts:
        bad = ~np.isfinite(value)
        if bad.any():
            count += int(bad.sum())
            first = first or f"{name} at {np.argwhere(bad)[:3].tolist()}"
    for k, record in enumerate(batch.infos()):
        for key, value in record.items():
            if key == "termination_reason":
                assert value in TERMINATION_REASONS.values(), f"info {k} {key}={value!r}"
                continue
            bad = ~np.isfinite(value)
            if np.any(bad):
                count += int(np.sum(bad))
                first = first or f"info {k} {key}={value!r}"
    return count, first


def _report(cell: str, record: dict) -> None:
    path = Path(REPORT)
    data = json.loads(path.read_text()) if path.is_file() else {"cells": {}}
    data["cells"][cell] = record
    cells = data["cells"].values()
    data["total"] = {key: sum(c[key] for c in cells) for key in ("follower_steps", "non_finite", "resets")}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")


@pytest.mark.parametrize("actions", KINDS)
@pytest.mark.parametrize("obs_mode", MODES)
@pytest.mark.parametrize("scenario", sorted(scenario_files()))
def test_soak_every_scenario_mode_and_action_kind(scenario, obs_mode, actions):
    if actions == "reference" and obs_mode == "image":
        pytest.skip("the reference policy does not read images (obs_mode image)")
    if actions == "reference" and obs_mode == "features" and SCALE < 2:
        pytest.skip("the features reference runs the whole pipeline per follower: soaked at OMNIFORM_SOAK_SCALE >= 2")
    W = max(1, round(WORLDS[obs_mode] * WORLD_SCALE))
    steps = max(1, int(STEPS[obs_mode] * SCALE))
    batch = FormationBatch(scenario, W, obs_mode, duration=DURATION[obs_mode])
    policy = FeedbackLinearizationPolicy(batch) if actions == "reference" else None
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    obs = batch.reset(seed=0)
    bad, first = _non_finite(batch, obs, np.zeros((W, batch.num_followers)))
    first = first and f"reset: {first}"
    resets = 0
    limit = 1.0 if batch.scenario.actuator_limits else ACTION_BOUND
    for t in range(steps):
        obs, reward, _, truncated = batch.step(_actions(actions, batch, policy, obs, rng))
        n, where = _non_finite(batch, obs, reward)
        bad, first = bad + n, first or (where and f"step {t}: {where}")
        assert np.abs(batch.last_action).max() <= limit
        done = truncated | ~batch.world.alive.any(axis=1)
        if done.any():
            obs = batch.reset(mask=done)
            resets += int(done.sum())
            if policy is not None and policy.features is not None:
                policy.reset()
            n, where = _non_finite(batch, obs, np.zeros((W, batch.num_followers)))
            bad, first = bad + n, first or (where and f"reset after step {t}: {where}")
    if REPORT:
        _report(f"{scenario}/{obs_mode}/{actions}", {"worlds": W, "steps": steps, "follower_steps":
                                                     steps * W * batch.num_followers, "resets": resets,
                                                     "non_finite": bad, "seconds": time.perf_counter() - start,
                                                     "scale": SCALE, "world_scale": WORLD_SCALE})
    assert bad == 0, f"{scenario}/{obs_mode}/{actions}: {bad} non-finite values, first {first}"
    assert resets >= W * math.floor(steps / batch.scenario.num_steps)  # every truncation was reset
