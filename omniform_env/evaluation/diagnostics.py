"""Diagnostics of the reference policy on estimated observations: which measured field sets its floor.

Each function runs eq. (13) (:class:`~omniform_env.policies.reference.FeedbackLinearizationPolicy`)
on a vision observation mode and changes one thing, so the image error it reaches says how much
that thing costs:

* :func:`pixel_error_statistics`: the estimated pixel of the followed robot against the true one
  along reference runs: bias, spread, and how correlated the error is from step to step;
* :func:`with_exact_fields`: eq. (13) with some summary fields replaced by the exact ones;
* :func:`with_scaled_gains`: eq. (13) with both gains scaled;
* :func:`low_passed`: eq. (13)'s command low-passed with the last command of the observation.

The command line is ``python baselines/vision_diagnostics.py``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from ..env.batch import TaskSpec
from ..env.layouts import SUMMARY_FIELDS
from ..env.modes import OracleObservation
from ..env.parallel import FormationEnv
from ..policies.reference import FeedbackLinearizationPolicy
from .harness import EvalSettings, evaluate

__all__ = ["EXACT_FIELD_SETS", "pixel_error_statistics", "with_exact_fields", "with_scaled_gains", "low_passed"]

EXACT_FIELD_SETS: dict[str, tuple[str, ...]] = {
    "none": (),
    "flow+own_motion": ("flow", "own_motion"),
    "pixel": ("pixel", "error"),
    "pixel+leader_term": ("pixel", "error", "leader_term"),
}
"""Named sets of summary fields that :func:`with_exact_fields` takes from the oracle."""


def _summary(result: dict[str, Any]) -> dict[str, float]:
    s = result["summary"]
    return {"image_error_after_transient": s["image_error_after_transient"]["mean"],
            "success_rate": s["success_rate"], "terminations": int(sum(s["terminations"].values()))}


def pixel_error_statistics(scenario: str = "random_leader", obs_mode: str = "segmented", num_worlds: int = 8,
                           seed: int = 100, steps: int = 400, skip: int = 100) -> dict[str, Any]:
    """The estimated followed pixel minus the true one, along eq. (13)'s runs in ``num_worlds`` worlds.

    Steps before ``skip`` (the transient) are left out. Returns the mean error norm, per follower
    the radial and tangential bias and spread (radial: along the true pixel's direction), the
    radial error's autocorrelation at lags of 1, 5 and 20 steps, and the spread of the flow and
    own-motion errors.
    """
    if not 0 <= skip < steps:
        raise ValueError(f"skip must be in [0, steps), got skip={skip}, steps={steps}")
    batch = TaskSpec.of(scenario, obs_mode).batch(num_worlds)
    policy = FeedbackLinearizationPolicy(batch)
    oracle = OracleObservation(batch.world)
    obs = batch.reset(seed=seed)
    pixel, direction, flow, own = [], [], [], []
    for t in range(steps):
        obs, *_ = batch.step(policy.act(obs))
        exact = oracle.observe()
        if t >= skip:
            pixel.append(obs[..., SUMMARY_FIELDS["pixel"]] - exact[..., SUMMARY_FIELDS["pixel"]])
            flow.append(obs[..., SUMMARY_FIELDS["flow"]] - exact[..., SUMMARY_FIELDS["flow"]])
            own.append(obs[..., SUMMARY_FIELDS["own_motion"]] - exact[..., SUMMARY_FIELDS["own_motion"]])
            p = exact[..., SUMMARY_FIELDS["pixel"]]
            direction.append(p / np.linalg.norm(p, axis=-1, keepdims=True))
    d, u = np.asarray(pixel, np.float64), np.asarray(direction, np.float64)  # (T, W, F, 2)
    radial = (d * u).sum(-1)
    tangential = d[..., 1] * u[..., 0] - d[..., 0] * u[..., 1]
    centred = radial - radial.mean(0)
    lags = [k for k in (1, 5, 20) if k < len(centred)]
    variance = (centred * centred).mean()
    autocorrelation = {k: float((centred[:-k] * centred[k:]).mean() / variance) if variance > 0 else float("nan")
                       for k in lags}
    followers = [{"radial_bias": float(radial[..., f].mean()), "radial_std": float(radial[..., f].std()),
                  "tangential_bias": float(tangential[..., f].mean()),
                  "tangential_std": float(tangential[..., f].std())}
                 for f in range(d.shape[2])]
    return {"pixel_error_mean": float(np.linalg.norm(d, axis=-1).mean()), "followers": followers,
            "radial_autocorrelation": autocorrelation, "flow_error_std": float(np.std(flow)),
            "own_motion_error_std": np.asarray(own).reshape(-1, 2).std(0).tolist()}


class _ExactFields:
    """Eq. (13) on the observation with ``fields`` replaced by the oracle's values (the same step)."""

    def __init__(self, env: FormationEnv, fields: Sequence[str]):
        self.env, self.fields = env, tuple(fields)
        self.reference = FeedbackLinearizationPolicy(env)
        self.oracle = OracleObservation(env.batch.world)

    def __call__(self, observations):
        exact = self.oracle.observe()[0]
        out = {}
        for agent, o in observations.items():
            o = o.copy()
            i = self.env.possible_agents.index(agent)
            for f in self.fields:
                o[SUMMARY_FIELDS[f]] = exact[i, SUMMARY_FIELDS[f]]
            out[agent] = self.reference.act(o[None])[0]
        return out


def with_exact_fields(names: Iterable[str], seeds: Iterable[int], scenario: str = "random_leader",
                      obs_mode: str = "segmented", transient: float = 10.0) -> dict[str, dict[str, float]]:
    """Eq. (13) with each named set of :data:`EXACT_FIELD_SETS` taken from the oracle; metrics by name."""
    names = list(names)
    unknown = [n for n in names if n not in EXACT_FIELD_SETS]
    if unknown:
        raise ValueError(f"unknown field set(s) {unknown} (available: {', '.join(EXACT_FIELD_SETS)})")
    env = FormationEnv(scenario, obs_mode=obs_mode)
    seeds = list(seeds)
    return {n: _summary(evaluate(env, _ExactFields(env, EXACT_FIELD_SETS[n]), seeds,
                                 EvalSettings(transient=transient))[0]) for n in names}


def with_scaled_gains(scales: Iterable[float], seeds: Iterable[int], scenario: str = "random_leader",
                      obs_mode: str = "segmented", transient: float = 10.0) -> dict[float, dict[str, float]]:
    """Eq. (13) with both gains (the scenario's k1, k2) multiplied by each scale; metrics by scale."""
    env = FormationEnv(scenario, obs_mode=obs_mode)
    sc = env.scenario
    seeds = list(seeds)
    out = {}
    for s in scales:
        if not np.isfinite(s) or s <= 0:
            raise ValueError(f"a gain scale must be a positive number, got {s!r}")
        policy = FeedbackLinearizationPolicy(env, k1=sc.k1 * s, k2=sc.k2 * s)
        out[float(s)] = _summary(evaluate(env, policy, seeds, EvalSettings(transient=transient))[0])
    return out


class _LowPassed:
    """``beta a_ref + (1 - beta) a_last``: eq. (13)'s action blended with the observation's last command."""

    def __init__(self, env: FormationEnv, beta: float):
        self.reference, self.beta = FeedbackLinearizationPolicy(env), beta

    def __call__(self, observations):
        out = {}
        for agent, o in observations.items():
            u = self.reference.act(o[None])[0].astype(np.float64)
            last = o[SUMMARY_FIELDS["last_command"]] / self.reference.action_scale
            out[agent] = (self.beta * u + (1 - self.beta) * last).astype(np.float32)
        return out


def low_passed(betas: Iterable[float], seeds: Iterable[int], scenario: str = "random_leader",
               obs_mode: str = "segmented", transient: float = 10.0) -> dict[float, dict[str, float]]:
    """Eq. (13)'s command low-passed with weight ``beta`` on the new command (1: eq. 13 itself)."""
    env = FormationEnv(scenario, obs_mode=obs_mode)
    seeds = list(seeds)
    out = {}
    for b in betas:
        if not 0 < b <= 1:
            raise ValueError(f"beta must be in (0, 1], got {b!r}")
        out[float(b)] = _summary(evaluate(env, _LowPassed(env, b), seeds, EvalSettings(transient=transient))[0])
    return out
