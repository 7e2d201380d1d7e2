"""One evaluation harness for any policy on any scenario: same seeds, same metrics, same plots.

A *policy* is a callable ``policy(observations: dict) -> actions: dict`` over the
live agents of a :class:`~omniform_env.env.FormationEnv`, optionally with a
``reset()`` method called at the start of every episode. :func:`make_policy`
builds the named ones (``reference``, ``zero``, ``random``) and, given a path,
a trained checkpoint (:class:`SB3Policy`). :func:`compare` runs several policies
on the same seeds and :func:`comparison_columns` lays them side by side.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from .env import FormationEnv
from .policies import FeedbackLinearizationPolicy
from .rendering import follower_colour, require
from .world import TERMINATION_REASONS

__all__ = [
    "EvalSettings",
    "Trace",
    "run_episode",
    "episode_metrics",
    "evaluate",
    "make_policy",
    "format_table",
    "plot_traces",
    "save_results",
    "POLICIES",
    "SB3Policy",
    "compare",
    "comparison_columns",
]


@dataclass
class EvalSettings:
    """How episodes are scored (saved with every result)."""

    transient: float = 10.0  # [s] metrics "after the transient" use t >= transient
    settle_tol: float = 1e-2  # image-error level for the settling time
    success_tol: float = 5e-2  # success: never terminated and final image error below this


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


def run_episode(env: FormationEnv, policy: Callable, seed: int) -> Trace:
    """Run one episode from ``env.reset(seed=seed)`` to its end and record it."""
    obs, infos = env.reset(seed=seed)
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
                reasons[i] = info["termination_reason"]
        times.append(float(env.world.time[0]))
        poses.append(env.world.poses[0].copy())
        t += 1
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


class SB3Policy:
    """A stable-baselines3 model as a harness policy, with parameter sharing over the followers.

    Args:
        model: anything with SB3's ``predict(obs (n, D), deterministic=...)``.
        normalizer: a ``VecNormalize`` (its ``normalize_obs`` is applied) or None.
        deterministic: use the mean action (default) rather than a sample.
        reference, residual_scale: for a residual policy, the action is
            ``reference.act(obs) + residual_scale * model's action`` (as in training).

    :meth:`act` maps observations ``(..., D)`` to actions ``(..., 2)``; calling
    the policy on a dict of observations returns the dict of actions.
    """

    def __init__(self, model, normalizer=None, deterministic: bool = True, reference=None,
                 residual_scale: float | None = None):
        if (reference is None) != (residual_scale is None):
            raise ValueError("a residual policy needs both reference and residual_scale")
        self.model = model
        self.normalizer = normalizer
        self.deterministic = deterministic
        self.reference = reference
        self.residual_scale = residual_scale

    def act(self, obs) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32)
        flat = o.reshape(-1, o.shape[-1])
        if self.normalizer is not None:
            flat = self.normalizer.normalize_obs(flat)
        actions, _ = self.model.predict(flat, deterministic=self.deterministic)
        actions = np.asarray(actions, dtype=np.float32).reshape(o.shape[:-1] + (-1,))
        if self.reference is not None:
            from .wrappers import residual_action

            actions = residual_action(self.reference, o, actions, self.residual_scale).astype(np.float32)
        return actions

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not observations:
            return {}
        agents = list(observations)
        actions = self.act(np.stack([observations[a] for a in agents]))
        return {a: actions[i] for i, a in enumerate(agents)}


POLICIES: dict[str, Callable[[FormationEnv], Callable]] = {
    "reference": FeedbackLinearizationPolicy,
    "zero": lambda env: ZeroPolicy(),
    "random": lambda env: RandomPolicy(),
}


def make_policy(name: str, env: FormationEnv) -> Callable:
    """A named policy for ``env`` (``reference``, ``zero``, ``random``) or a checkpoint folder's PPO policy."""
    if name in POLICIES:
        return POLICIES[name](env)
    if Path(name).is_dir():
        from .training import checkpoint_policy

        return checkpoint_policy(name, env=env)
    raise ValueError(f"unknown policy {name!r} (available: {', '.join(POLICIES)}, or a checkpoint folder)")


def evaluate(env: FormationEnv, policy: Callable, seeds: Iterable[int], settings: EvalSettings | None = None,
             progress: bool = False, desc: str = "episodes") -> tuple[dict[str, Any], list[Trace]]:
    """Run ``policy`` on ``env`` once per seed; returns (results, traces).

    ``results`` holds the per-episode metrics, their summary and the settings.
    """
    settings = settings or EvalSettings()
    seeds = list(seeds)
    iterator: Iterable[int] = seeds
    if progress:
        try:
            from tqdm import tqdm

            iterator = tqdm(seeds, desc=desc, unit="ep")
        except ImportError:
            pass
    traces = [run_episode(env, policy, s) for s in iterator]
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


def comparison_columns(results: dict[str, dict[str, Any]], per_follower: bool = False) -> dict[str, dict[str, Any]]:
    """Side-by-side table columns: one per policy (all followers), or per policy and follower."""
    cols = {}
    for label, res in results.items():
        sc = summary_columns(res)
        if per_follower:
            for a in res["agents"]:
                cols[f"{label}:{a.replace('follower_', 'f')}"] = sc[a]
        cols[label] = sc["all"]
    return cols


def _fmt(x: float, sci: bool = False) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.2e}" if sci else f"{x:.3f}"


TABLE_ROWS = [
    ("image error, after transient", "image_error_after_transient", True),
    ("image error, final", "image_error_final", True),
    ("settling time [s]", "settling_time", False),
    ("world error, after transient", "world_error_after_transient", False),
    ("control effort |u|^2", "control_effort", False),
]


def format_table(columns: dict[str, dict[str, Any]]) -> str:
    """A plain-text table: one row per metric, one column per labelled summary."""
    names = list(columns)
    width = max(30, *(len(r[0]) for r in TABLE_ROWS))
    colw = max(12, *(len(n) + 2 for n in names))
    lines = ["metric".ljust(width) + "".join(n.rjust(colw) for n in names)]
    lines.append("-" * len(lines[0]))
    for label, key, sci in TABLE_ROWS:
        lines.append(label.ljust(width) + "".join(_fmt(columns[n][key], sci).rjust(colw) for n in names))
    lines.append("success rate".ljust(width) + "".join(_fmt(columns[n]["success_rate"]).rjust(colw) for n in names))
    reasons = sorted({r for n in names for r in columns[n]["terminations"]})
    for r in reasons:
        lines.append(f"terminations: {r}".ljust(width)
                     + "".join(str(columns[n]["terminations"].get(r, 0)).rjust(colw) for n in names))
    return "\n".join(lines)


def summary_columns(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Table columns of one evaluation: each follower, then all followers."""
    s = results["summary"]
    cols = {}
    for i, a in enumerate(results["agents"]):
        cols[a] = {k: s[k]["per_follower"][i] for _, k, _ in TABLE_ROWS}
        cols[a]["success_rate"] = float(np.mean([ep["success"][i] for ep in results["episodes"]]))
        cols[a]["terminations"] = {}
        for ep in results["episodes"]:
            r = ep["termination_reason"][i]
            if r is not None:
                cols[a]["terminations"][r] = cols[a]["terminations"].get(r, 0) + 1
    cols["all"] = {k: s[k]["mean"] for _, k, _ in TABLE_ROWS}
    cols["all"]["success_rate"] = s["success_rate"]
    cols["all"]["terminations"] = s["terminations"]
    return cols


def plot_traces(traces: dict[str, list[Trace]], env: FormationEnv, out_dir: Path) -> list[Path]:
    """Figure-4 style plots of the first episode of each labelled run; returns the files written.

    ``traces``: label -> traces. Writes ``trajectories.png``, ``image_error.png``
    and ``commands.png``; several labels are overlaid (solid, dashed, ...).
    """
    require("matplotlib", "plots")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    styles = ["-", "--", ":", "-."]
    L = env.world.num_leaders
    names = list(env.scenario.robot_names)
    files = []

    fig, ax = plt.subplots(figsize=(7, 6))
    # leaders move the same in every run of a seed: draw them once, from the longest episode
    longest = max(range(len(traces)), key=lambda k: len(list(traces.values())[k][0].poses))
    for k, (label, trs) in enumerate(traces.items()):
        tr = trs[0]
        for j in range(tr.poses.shape[1]):
            colour = "tab:red" if j < L else follower_colour(j - L)
            if j < L and k != longest:
                continue
            ax.plot(tr.poses[:, j, 0], tr.poses[:, j, 1], styles[k % 4], color=colour, lw=1.2,
                    label=f"{names[j]}" + (f" ({label})" if len(traces) > 1 and j >= L else ""))
            ax.plot(*tr.poses[0, j, :2], "o", color=colour, ms=4)
    ax.set_aspect("equal")
    ax.set_xlabel("X [mirror heights]")
    ax.set_ylabel("Y [mirror heights]")
    ax.set_title(f"{env.scenario.name}: world trajectories (seed {next(iter(traces.values()))[0].seed})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    files.append(out_dir / "trajectories.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    for k, (label, trs) in enumerate(traces.items()):
        tr = trs[0]
        for i, a in enumerate(tr.agents):
            ax.semilogy(tr.time, tr.image_error[:, i], styles[k % 4], color=follower_colour(i), lw=1.0,
                        label=a + (f" ({label})" if len(traces) > 1 else ""))
    for seg in env.scenario.leaders[0].schedule or ():
        if seg[0] > 0:
            ax.axvline(seg[0], color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|image error|")
    ax.set_title("image error of the followed robot")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    files.append(out_dir / "image_error.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for k, (label, trs) in enumerate(traces.items()):
        tr = trs[0]
        for i, a in enumerate(tr.agents):
            for row, name in enumerate(["v_f", "omega_f"]):
                axes[row].plot(tr.time, tr.command[:, i, row], styles[k % 4], color=follower_colour(i), lw=1.0,
                               label=a + (f" ({label})" if len(traces) > 1 else ""))
                axes[row].set_ylabel(name)
    axes[0].set_title("commands")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)
    files.append(out_dir / "commands.png")
    fig.savefig(files[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    return files


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def save_results(out_dir: Path, results: dict[str, Any], config: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``results.json`` and the resolved ``config.yaml`` into ``out_dir``."""
    import yaml

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    res = out_dir / "results.json"
    res.write_text(json.dumps(_jsonable({"config": config, **results}), indent=2))
    cfg = out_dir / "config.yaml"
    cfg.write_text(yaml.safe_dump(_jsonable(config), sort_keys=False))
    return res, cfg
