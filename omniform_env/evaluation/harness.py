"""One evaluation harness for any policy on any scenario: same seeds, same metrics, same plots.

A *policy* is a callable ``policy(observations: dict) -> actions: dict`` over the
live agents of a :class:`~omniform_env.env.parallel.FormationEnv`, optionally with a
``reset()`` method called at the start of every episode. :func:`make_policy`
builds the named ones (``reference``, ``zero``, ``random``); trained checkpoints
come from :func:`omniform_env.rl.make_policy`, which knows both. :func:`compare`
runs several policies on the same seeds; :mod:`.reports` lays them side by side.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..checks import check_real, check_seed
from ..env.parallel import FormationEnv
from ..policies.filtered import FilteredReferencePolicy
from ..policies.reference import FeedbackLinearizationPolicy
from ..sim.world import TERMINATION_REASONS

__all__ = [
    "EvalSettings",
    "Trace",
    "run_episode",
    "episode_metrics",
    "evaluate",
    "make_policy",
    "POLICIES",
    "ZeroPolicy",
    "RandomPolicy",
    "compare",
]


@dataclass
class EvalSettings:
    """How episodes are scored (saved with every result)."""

    transient: float = 10.0  # [s] metrics "after the transient" use t >= transient
    settle_tol: float = 1e-2  # image-error level for the settling time
    success_tol: float = 5e-2  # success: never terminated and final image error below this

    def __post_init__(self):
        self.transient = check_real(self.transient, "transient [s]", low=0.0)
        self.settle_tol = check_real(self.settle_tol, "settle_tol", low=0.0, low_open=True)
        self.success_tol = check_real(self.success_tol, "success_tol", low=0.0, low_open=True)


@dataclass
class Trace:
    """One episode, step by step (T steps, F followers, N robots)."""

    seed: int
    time: np.ndarray  # (T,)
    image_error: np.ndarray  # (T, F); NaN after a follower ended
    world_error: np.ndarray  # (T, F)
    command: np.ndarray  # (T, F, 2)
    poses: np.ndarray  # (T + 1, N, 3), including the initial state
    reasons: list = field(default_factory=list)  # per follower: None or termination reason
    agents: list = field(default_factory=list)


def run_episode(env: FormationEnv, policy: Callable, seed: int,
                on_step: Callable[[FormationEnv, dict], None] | None = None) -> Trace:
    """Run one episode from ``env.reset(seed=seed)`` to its end and record it.

    ``on_step(env, observations)``, if given, is called after the reset and after every step
    (a video recorder: :class:`~omniform_env.evaluation.video.RolloutRecorder`).
    """
    obs, infos = env.reset(seed=seed)
    if on_step is not None:
        on_step(env, obs)
    if hasattr(policy, "reset"):
        policy.reset()
    agents = list(env.possible_agents)
    idx = {a: i for i, a in enumerate(agents)}
    F, T = len(agents), env.scenario.num_steps
    img = np.full((T, F), np.nan)
    wld = np.full((T, F), np.nan)
    cmd = np.full((T, F, 2), np.nan)
    poses = [env.world.poses[0].copy()]
    times = []
    reasons = [None] * F
    t = 0
    while env.agents:
        # observations of followers that ended last step are dropped: they take no action
        obs, _, term, trunc, infos = env.step(policy({a: obs[a] for a in env.agents}))
        for a, info in infos.items():
            i = idx[a]
            img[t, i] = info["image_error"]
            wld[t, i] = info["world_error"]
            cmd[t, i] = info["command"]
            if term[a]:
                reasons[i] = TERMINATION_REASONS[info["termination_code"]]
        times.append(float(env.world.time[0]))
        poses.append(env.world.poses[0].copy())
        t += 1
        if on_step is not None:
            on_step(env, obs)
    return Trace(seed, np.array(times), img[:t], wld[:t], cmd[:t], np.array(poses), reasons, agents)


def _settling_time(time: np.ndarray, err: np.ndarray, tol: float) -> float:
    """First time after which ``err`` stays below ``tol`` to the end (NaN if it never does)."""
    above = ~(err < tol)
    if above[-1]:
        return math.nan
    last = np.flatnonzero(above)
    return float(time[last[-1] + 1]) if last.size else float(time[0])


def episode_metrics(trace: Trace, settings: EvalSettings) -> dict[str, Any]:
    """Per-follower metrics of one episode (lists indexed like ``trace.agents``)."""
    late = trace.time >= settings.transient - 1e-9
    out = {"seed": trace.seed, "image_error_after_transient": [], "image_error_final": [],
           "settling_time": [], "world_error_after_transient": [], "control_effort": [],
           "terminated": [], "termination_reason": list(trace.reasons), "success": []}
    for i in range(len(trace.agents)):
        e = trace.image_error[:, i]
        alive = ~np.isnan(e)
        final = float(e[alive][-1]) if alive.any() else math.nan
        out["image_error_after_transient"].append(float(np.nanmean(e[late])) if (late & alive).any() else math.nan)
        out["image_error_final"].append(final)
        out["settling_time"].append(_settling_time(trace.time[alive], e[alive], settings.settle_tol)
                                    if alive.any() else math.nan)
        w = trace.world_error[:, i]
        out["world_error_after_transient"].append(float(np.nanmean(w[late])) if (late & alive).any() else math.nan)
        out["control_effort"].append(float(np.nanmean(np.sum(trace.command[:, i] ** 2, axis=-1))))
        out["terminated"].append(trace.reasons[i] is not None)
        out["success"].append(trace.reasons[i] is None and final < settings.success_tol)
    return out


def _summary(episodes: list[dict], agents: list[str]) -> dict[str, Any]:
    """Aggregate over episodes: per follower and over all followers."""
    keys = ["image_error_after_transient", "image_error_final", "settling_time",
            "world_error_after_transient", "control_effort"]
    summary: dict[str, Any] = {}
    for k in keys:
        arr = np.array([ep[k] for ep in episodes], dtype=float)  # (episodes, F)
        summary[k] = {"per_follower": [_nanmean(arr[:, i]) for i in range(len(agents))],
                      "mean": _nanmean(arr), "std": _nanstd(arr)}
    summary["success_rate"] = float(np.mean([ep["success"] for ep in episodes]))
    reasons = {r: 0 for r in TERMINATION_REASONS.values() if r is not None}
    for ep in episodes:
        for r in ep["termination_reason"]:
            if r is not None:
                reasons[r] += 1
    summary["terminations"] = reasons
    summary["episodes"] = len(episodes)
    return summary


def _nanmean(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.nanmean(a)) if np.isfinite(a).any() else math.nan


def _nanstd(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.nanstd(a)) if np.isfinite(a).any() else math.nan


class ZeroPolicy:
    """Stands still: the trivial baseline."""

    def __call__(self, observations):
        return {a: np.zeros(2, dtype=np.float32) for a in observations}


class RandomPolicy:
    """Uniform random actions from a seeded generator (re-seeded per episode by the harness)."""

    def __init__(self, seed: int = 0):
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def reset(self):
        self.rng = np.random.default_rng(self.seed)

    def __call__(self, observations):
        return {a: self.rng.uniform(-1, 1, 2).astype(np.float32) for a in observations}


POLICIES: dict[str, Callable[[FormationEnv], Callable]] = {
    "reference": FeedbackLinearizationPolicy,
    "filtered_reference": FilteredReferencePolicy,
    "zero": lambda env: ZeroPolicy(),
    "random": lambda env: RandomPolicy(),
}


def make_policy(name: str, env: FormationEnv) -> Callable:
    """A named policy for ``env`` (``reference``, ``zero``, ``random``); :func:`omniform_env.rl.make_policy` adds
    checkpoints."""
    if name in POLICIES:
        return POLICIES[name](env)
    raise ValueError(f"unknown policy {name!r} (available: {', '.join(POLICIES)}; a checkpoint folder "
                     f"loads through omniform_env.rl.make_policy)")


def evaluate(env: FormationEnv, policy: Callable, seeds: Iterable[int], settings: EvalSettings | None = None,
             progress: bool = False, desc: str = "episodes",
             on_step: Callable[[FormationEnv, dict], None] | None = None) -> tuple[dict[str, Any], list[Trace]]:
    """Run ``policy`` on ``env`` once per seed; returns (results, traces).

    ``results`` holds the per-episode metrics, their summary and the settings. ``on_step``:
    :func:`run_episode`'s hook, for the first seed's episode only (its video).
    """
    settings = settings or EvalSettings()
    if isinstance(seeds, (int, str)) or not hasattr(seeds, "__iter__"):
        raise ValueError(f"seeds must be an iterable of seeds (e.g. range(5)), got {seeds!r}")
    seeds = [check_seed(s, "evaluation seed") for s in seeds]
    if not seeds or None in seeds:
        raise ValueError(f"evaluate needs at least one seed, each an integer >= 0, got {seeds!r}")
    iterator: Iterable[int] = seeds
    if progress:
        try:
            from tqdm import tqdm

            iterator = tqdm(seeds, desc=desc, unit="ep")
        except ImportError:
            pass
    traces = [run_episode(env, policy, s, on_step if k == 0 else None) for k, s in enumerate(iterator)]
    episodes = [episode_metrics(t, settings) for t in traces]
    agents = list(env.possible_agents)
    results = {"agents": agents, "settings": asdict(settings), "episodes": episodes,
               "summary": _summary(episodes, agents)}
    return results, traces


def compare(env: FormationEnv, policies: dict[str, Callable], seeds: Iterable[int],
            settings: EvalSettings | None = None, progress: bool = False
            ) -> tuple[dict[str, dict[str, Any]], dict[str, list[Trace]]]:
    """Evaluate each labelled policy on the same ``seeds``; returns (results, traces) keyed by label."""
    seeds = list(seeds)
    results, traces = {}, {}
    for label, policy in policies.items():
        results[label], traces[label] = evaluate(env, policy, seeds, settings, progress, desc=label)
    return results, traces


