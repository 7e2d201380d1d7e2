"""Stepping speed and peak memory of omniform_env beside mpe2 and VMAS, in one run (figures only).

    python -m omniform_env benchmark --ppo --out docs/results/benchmark_env    # the full grid, ~7 min on 2 cores
    python -m omniform_env benchmark --quick                           # shorter time boxes

(``python baselines/benchmark_env.py`` runs the same.)

One run measures, each configuration ("cell") in a fresh Python process so that
peak memory does not accumulate:

- ``single``: the PettingZoo :class:`FormationEnv` (``--scenario``) in every observation mode;
- ``batch``: :class:`FormationBatch` at every ``--worlds`` W in every mode;
- ``followers``: a column (each follower follows the robot ahead, built from
  ``configs/scenarios/column.yaml``) with F = ``--followers`` followers, W = ``--follower-worlds``;
- ``peer`` (with the ``bench`` extra, ``pip install 'omniform_env[bench]'``): mpe2
  ``simple_spread_v4`` (``_v3`` before mpe2 1.2; continuous actions, one parallel env) and
  VMAS ``navigation`` (lidar) and ``simple_spread`` on the CPU at every W;
- ``vec_env`` (``--vec-env``): the SB3 adapter at every W.

Every environment gets the same policy: zero actions for every agent (``--actions
random``: uniform draws in each action space, 16 sets drawn once and cycled, so that
the followers drive and their cameras change floor cells as in training). One env-step
is one step of one world (all its agents); agent-steps (follower-steps for
omniform_env) are env-steps times agents per world. Terminations are switched off, so
every step steps every agent. With zero actions the followers stand still and their
leader drives away; so that every cell times the same part of an episode (the
followed robot in view, whatever the number of steps a cell gets), every environment
is reset after ``--episode-steps`` steps, outside the clock (mpe2's ``max_cycles`` and
the scenarios' ``duration`` are longer than that). ``in view``: the fraction of
followers that saw the robot they follow at the end of the cell.

Each cell builds, resets (``reset_s``), warms up (at most ``--warmup-steps`` steps or
``--warmup-seconds``), then times at most ``--steps`` steps or ``--seconds`` seconds of
stepping, whichever comes first (at least one step each). Memory: the child's peak
RSS (``ru_maxrss``), and ``net`` = peak minus the peak right after the imports, i.e.
what the environment added; ``MB/world`` = net / W. This package's compiled kernels run
on ``--threads`` threads (``OMNIFORM_ENV_THREADS``, default 1: blocks of worlds at once,
the same results) and torch (VMAS, SB3) without autograd on ``--torch-threads`` threads
(default: as many), so that a run compares the two on the same cores; more threads
stall when other processes share the cores. numpy uses its BLAS as the environment
configures it (the thread variables are saved with the machine information).

The ratios against the peers, with the project's targets, are printed after the table; with
``--out`` everything is written to ``results.json`` together with the resolved
settings and the machine, and the printed table to ``table.txt``. ``--ppo`` also
times PPO end to end (configs/ppo.yaml's settings, 1 and 2 torch threads).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import importlib.util
import itertools
import json
import os
import platform
import resource
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path

import numpy as np
import yaml

from ..backend import BACKEND_VARIABLE, KERNEL_MODULES, get_backend
from ..env.batch import FormationBatch
from ..env.parallel import FormationEnv
from ..extras import THREADS_VARIABLE
from ..sim.scenario import CONFIG_DIR, load_scenario
from . import command_parser, nonnegative_float, nonnegative_int, positive_float, positive_int, run

OBS_MODES = ("oracle", "features", "segmented")
VISION_MODES = ("features", "segmented")
BACKENDS = ("numba", "numpy")   # the kernels of omniform_env.backend.get_backend, fastest first
VMAS_SCENARIOS = ("navigation", "simple_spread")
MPE2_SPREAD_VERSIONS = ("simple_spread_v4", "simple_spread_v3")  # newest first: mpe2 1.2 renamed v3 to v4


def mpe2_spread_name() -> str:
    """The newest ``simple_spread`` module of the installed mpe2, found without importing mpe2.

    The newest name when mpe2 is not installed (its cells are then skipped anyway).
    """
    spec = importlib.util.find_spec("mpe2")
    for folder in (spec.submodule_search_locations or []) if spec else []:
        for name in MPE2_SPREAD_VERSIONS:
            if (Path(folder) / f"{name}.py").is_file() or (Path(folder) / name / "__init__.py").is_file():
                return name
    return MPE2_SPREAD_VERSIONS[0]


MPE2_ENV = mpe2_spread_name()
"""The mpe2 peer's env: ``simple_spread_v4`` (mpe2 >= 1.2) or ``simple_spread_v3`` (older mpe2)."""
BENCH_EXTRA = "pip install 'omniform_env[bench]'"
PART_KERNELS = KERNEL_MODULES   # the compiled kernels a step calls from Python, by module: what a parts cell times
_RESULT_MARK = "BENCHMARK_CELL "


@dataclass(frozen=True)
class Budget:
    """Time box of one cell: warm-up, then at most ``max_steps`` steps or ``max_seconds`` seconds.

    Every ``episode_steps`` steps (warm-up included) the environment is reset, off the clock.
    """

    max_steps: int = 10_000
    max_seconds: float = 5.0
    warmup_steps: int = 20
    warmup_seconds: float = 2.0
    episode_steps: int = 100

    def __post_init__(self):
        for name in ("max_steps", "warmup_steps", "episode_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        for name in ("max_seconds", "warmup_seconds"):
            if not float(getattr(self, name)) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")


QUICK = Budget(max_steps=2_000, max_seconds=1.0, warmup_steps=3, warmup_seconds=0.5, episode_steps=100)


# ----------------------------------------------------------------------------- scenarios


def benchmark_scenario(scenario: str | dict, budget: Budget) -> dict:
    """``scenario`` as a plain dict, terminations off and longer than an episode of the benchmark."""
    sc = load_scenario(scenario)
    data = copy.deepcopy(sc.raw)
    data["termination"] = {"lost": False, "collision": False}
    data["duration"] = sc.dt * (budget.episode_steps + 2)
    return data


def column_scenario(num_followers: int, template: str | Path = CONFIG_DIR / "scenarios" / "column.yaml") -> dict:
    """A chain of ``num_followers`` followers, each following the robot ahead (``column.yaml``'s slot)."""
    if int(num_followers) < 1:
        raise ValueError(f"num_followers must be >= 1, got {num_followers!r}")
    data = yaml.safe_load(Path(template).read_text())
    slot = {k: data["followers"][0][k] for k in ("r_d", "alpha_d_deg")}
    F = int(num_followers)
    data.update(name=f"column_{F}", id=f"Column{F}-v0",
                description=f"{F} followers in single file, each following the one ahead.",
                followers=[{"follows": "leader_0" if i == 0 else f"follower_{i - 1}", **slot} for i in range(F)])
    load_scenario(data)  # validate here, not in the child
    return data


# ----------------------------------------------------------------------------- one cell, in this process


def _peak_rss_mb() -> float:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024  # bytes on macOS, KiB on Linux


class _Episodes:
    """Steps ``step`` on the clock and calls ``reset`` off it every ``episode_steps`` steps."""

    def __init__(self, reset, step, episode_steps: int):
        self.reset, self.step, self.episode_steps = reset, step, episode_steps
        self.since_reset = 0
        self.resets = 0

    def run(self, max_steps: int, max_seconds: float) -> tuple[int, float]:
        """Step until ``max_steps`` steps or ``max_seconds`` of stepping (at least once); ``(steps, seconds)``."""
        n, clock = 0, 0.0
        while n < max_steps and (n == 0 or clock < max_seconds):
            if self.since_reset >= self.episode_steps:
                self.reset()
                self.since_reset = 0
                self.resets += 1
            t = time.perf_counter()
            self.step()
            clock += time.perf_counter() - t
            n += 1
            self.since_reset += 1
        return n, clock


def _in_view(world) -> float:
    """Fraction of followers whose followed robot is inside the sensor annulus."""
    r = np.linalg.norm(world.followed_pixel(), axis=-1)
    return float(np.mean((r >= world.scenario.r_min) & (r < world.scenario.r_max)))


def _import(kind: str) -> None:
    """Import what ``kind`` needs before the memory baseline is read."""
    if kind == "vmas":
        import torch  # noqa: F401
        import vmas  # noqa: F401
    elif kind == "mpe2":
        importlib.import_module(f"mpe2.{MPE2_ENV}")
    elif kind == "sb3_vec_env":
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401


ACTIONS = ("zero", "random")
"""The benchmark's action policies: zeros, or uniform draws in each action space (``RANDOM_SETS`` of them, cycled)."""
RANDOM_SETS = 16


def _policy(kind: str, boxes: list[tuple], wrap=None):
    """The step's actions: ``RANDOM_SETS`` draws (``kind`` random, seed 0) or one set of zeros, cycled.

    ``boxes``: ``(low, high, shape)`` of each action array of a step; ``wrap`` turns the list of
    arrays into what the environment's ``step`` takes (default: the list).
    """
    if kind not in ACTIONS:
        raise ValueError(f"unknown actions {kind!r} (available: {', '.join(ACTIONS)})")
    rng = np.random.default_rng(0)
    sets = [[np.zeros(shape, np.float32) for _, _, shape in boxes]] if kind == "zero" else [
        [rng.uniform(low, high, shape).astype(np.float32) for low, high, shape in boxes] for _ in range(RANDOM_SETS)]
    cycle = itertools.cycle([(wrap or list)(arrays) for arrays in sets])
    return lambda: next(cycle)


def _build(spec: dict):
    """``(reset, step, num_worlds, agents_per_world, world_or_None, context)`` for one cell."""
    kind, W = spec["kind"], int(spec["num_worlds"])
    policy = spec.get("actions", "zero")
    if spec.get("pipeline") == "numpy":           # the NumPy pipeline on the compiled sensor
        spec = dict(spec, scenario=copy.deepcopy(spec["scenario"]))
        spec["scenario"].setdefault("sensor", {})["compiled_pipeline"] = 0
    if kind == "formation_env":
        if W != 1:
            raise ValueError(f"formation_env is one world, got num_worlds={W}")
        env = FormationEnv(spec["scenario"], obs_mode=spec["obs_mode"])
        agents = env.possible_agents
        spaces = [env.action_space(a) for a in agents]
        actions = _policy(policy, [(b.low, b.high, b.shape) for b in spaces], lambda x: dict(zip(agents, x)))
        return (lambda: env.reset(seed=0)), (lambda: env.step(actions())), 1, len(agents), \
            env.world, contextlib.nullcontext()
    if kind == "formation_batch":
        batch = FormationBatch(spec["scenario"], W, spec["obs_mode"])
        actions = _policy(policy, [(-1.0, 1.0, (W, batch.num_followers, 2))], lambda x: x[0].astype(np.float64))
        return (lambda: batch.reset(seed=0)), (lambda: batch.step(actions())), W, batch.num_followers, \
            batch.world, contextlib.nullcontext()
    if kind == "sb3_vec_env":
        import torch

        from ..rl import make_sb3_vec_env

        torch.set_num_threads(int(spec["torch_threads"]))
        venv = make_sb3_vec_env(spec["scenario"], W, obs_mode=spec["obs_mode"])
        box = venv.action_space
        actions = _policy(policy, [(box.low, box.high, (venv.num_envs, *box.shape))], lambda x: x[0])
        F = venv.num_envs // W
        return (lambda: venv.reset(seed=0)), (lambda: venv.step(actions())), W, F, None, contextlib.nullcontext()
    if kind == "mpe2":
        simple_spread = importlib.import_module(f"mpe2.{MPE2_ENV}")
        if W != 1 or spec["name"] != MPE2_ENV:
            raise ValueError(f"mpe2 cells are one {MPE2_ENV} env, got {spec['name']!r} at num_worlds={W}")
        env = simple_spread.parallel_env(continuous_actions=True, max_cycles=int(spec["max_cycles"]))
        agents = env.possible_agents
        spaces = [env.action_space(a) for a in agents]
        actions = _policy(policy, [(b.low, b.high, b.shape) for b in spaces],
                          lambda x: {a: v.astype(b.dtype) for a, v, b in zip(agents, x, spaces)})
        return (lambda: env.reset(seed=0)), (lambda: env.step(actions())), 1, len(agents), None, \
            contextlib.nullcontext()
    if kind == "vmas":
        import torch
        import vmas

        torch.set_num_threads(int(spec["torch_threads"]))
        env = vmas.make_env(scenario=spec["name"], num_envs=W, device="cpu", continuous_actions=True, seed=0)
        spaces = list(env.action_space)
        actions = _policy(policy, [(b.low, b.high, (W, *b.shape)) for b in spaces],
                          lambda x: [torch.from_numpy(v) for v in x])
        return env.reset, (lambda: env.step(actions())), W, env.n_agents, None, torch.no_grad()
    raise ValueError(f"unknown cell kind {kind!r} (formation_env, formation_batch, sb3_vec_env, mpe2, vmas)")


class _KernelTimers:
    """Wall time spent inside each kernel of :data:`PART_KERNELS` during the steps (a parts cell).

    Installed after the warm-up, when every kernel of the step is compiled (a kernel compiled
    later would see a timer where it calls another kernel); counts only while :meth:`step` runs,
    not during the resets between episodes.
    """

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._on = False
        self._saved = []

    def install(self) -> None:
        from ..extras import kernel_module

        for module_name, names in PART_KERNELS.items():
            module = kernel_module(module_name)
            for name in names:
                key = f"{module_name.split('.')[1]}.{name}"
                self.seconds[key], self.calls[key] = 0.0, 0
                self._saved.append((module, name, getattr(module, name)))
                setattr(module, name, self._timed(getattr(module, name), key))

    def _timed(self, fn, key):
        def timed(*args):
            if not self._on:
                return fn(*args)
            t = time.perf_counter()
            try:
                return fn(*args)
            finally:
                self.seconds[key] += time.perf_counter() - t
                self.calls[key] += 1
        return timed

    def remove(self) -> None:
        for module, name, fn in self._saved:
            setattr(module, name, fn)
        self._saved = []

    def step(self, step):
        """``step`` with the timers counting."""
        def timed_step():
            self._on = True
            try:
                return step()
            finally:
                self._on = False
        return timed_step


def measure(spec: dict) -> dict:
    """Run one cell in this process and return its figures (``spec``: see :func:`cell_specs`).

    Memory figures are only per-configuration when this process ran nothing before:
    :func:`run_cell` calls this in a fresh interpreter.
    """
    budget = Budget(**spec["budget"])
    if spec.get("backend"):
        os.environ[BACKEND_VARIABLE] = spec["backend"]
    if spec.get("threads"):
        os.environ[THREADS_VARIABLE] = str(spec["threads"])
    _import(spec["kind"])
    import_rss = _peak_rss_mb()
    t0 = time.perf_counter()
    reset, step, W, agents, world, context = _build(spec)
    t1 = time.perf_counter()
    with context:
        reset()
        t2 = time.perf_counter()
        episodes = _Episodes(reset, step, budget.episode_steps)
        warm, _ = episodes.run(budget.warmup_steps, budget.warmup_seconds)
        timers = _KernelTimers() if spec.get("parts") else None
        if timers is not None:
            timers.install()
            episodes.step = timers.step(step)
        try:
            steps, seconds = episodes.run(budget.max_steps, budget.max_seconds)
        finally:
            if timers is not None:
                timers.remove()
    peak = _peak_rss_mb()
    rate = steps / seconds
    out = {
        "build_s": t1 - t0, "reset_s": t2 - t1, "warmup_steps": warm, "steps": steps, "seconds": seconds,
        "resets": episodes.resets, "num_worlds": W, "agents_per_world": agents,
        "batch_steps_per_s": rate, "env_steps_per_s": rate * W, "agent_steps_per_s": rate * W * agents,
        "peak_rss_mb": peak, "import_rss_mb": import_rss, "net_rss_mb": max(peak - import_rss, 0.0),
    }
    out["net_rss_per_world_mb"] = out["net_rss_mb"] / W
    if timers is not None:                         # microseconds per step in each kernel, the rest outside them
        used = {k: v for k, v in timers.seconds.items() if timers.calls[k]}
        out["parts_us_per_step"] = {k: v / steps * 1e6 for k, v in used.items()}
        out["parts_calls_per_step"] = {k: timers.calls[k] / steps for k in used}
        out["parts_us_per_step"]["rest (Python, NumPy)"] = (seconds - sum(used.values())) / steps * 1e6
    if world is not None:
        out["in_view"] = _in_view(world)
    return out


def available_backends() -> tuple[str, ...]:
    """The sensor backends this machine can run, fastest first (numba: a core dependency, where it imports)."""
    return BACKENDS if importlib.util.find_spec("numba") is not None else ("numpy",)


# ----------------------------------------------------------------------------- one cell, in a fresh process


def run_cell(spec: dict, *, timeout_s: float = 900.0, memory_limit_gb: float | None = None) -> dict:
    """Run ``measure(spec)`` in a fresh interpreter; returns the spec with its figures or an ``error``."""
    env = dict(os.environ, PYGAME_HIDE_SUPPORT_PROMPT="1")
    package_root = str(Path(__file__).resolve().parents[2])  # the child imports this same package
    env["PYTHONPATH"] = os.pathsep.join([package_root] + [p for p in [env.get("PYTHONPATH")] if p])
    cmd = [sys.executable, "-m", __name__, "--cell", json.dumps(spec)]
    if memory_limit_gb is not None:
        cmd += ["--memory-limit-gb", str(memory_limit_gb)]
    result = {k: v for k, v in spec.items() if k not in ("scenario", "budget")}
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env)
    except subprocess.TimeoutExpired:
        return {**result, "error": f"timed out after {timeout_s:.0f} s"}
    lines = [line for line in proc.stdout.splitlines() if line.startswith(_RESULT_MARK)]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        return {**result, "error": f"exit code {proc.returncode}: {' | '.join(tail)}"}
    return {**result, **json.loads(lines[-1][len(_RESULT_MARK):])}


def _cell_main(spec_json: str, memory_limit_gb: float | None) -> int:
    """Child side of :func:`run_cell`: print one marked JSON line (figures or the error)."""
    if memory_limit_gb is not None:  # a runaway cell fails alone instead of taking the machine with it
        limit = int(memory_limit_gb * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    try:
        out = measure(json.loads(spec_json))
    except Exception as exc:  # MemoryError included: reported in the table, the run goes on
        out = {"error": f"{type(exc).__name__}: {exc}"[:500]}
    print(_RESULT_MARK + json.dumps(out), flush=True)
    return 0


# ----------------------------------------------------------------------------- the grid


def peers_available() -> dict[str, bool]:
    """Which peer libraries of the ``bench`` extra are installed (without importing them)."""
    return {name: importlib.util.find_spec(name) is not None for name in ("mpe2", "vmas")}


def cell_specs(*, scenario: str = "random_leader", obs_modes=OBS_MODES, worlds=(1, 32, 1024),
               followers=(2, 8, 32), follower_worlds: int = 1, peers: bool = True, vec_env: bool = False,
               torch_threads: int = 1, budget: Budget = Budget(),
               backends=None, threads: int = 1, points=(), actions: str = "zero") -> tuple[list[dict], list[str]]:
    """The cells of one run, in run order, and the lines saying what was skipped.

    Peers run right after the omniform_env cells they are compared with, so that
    both see the same load on a shared machine. Vision-mode cells of the single
    env and the batch run once per sensor backend in ``backends`` (default: every
    available one, fastest first); the follower-count cells with the first.
    ``points``: K values (``sensor.max_features``) at which the largest batch's
    ``features`` and ``segmented`` cells run again (group ``points``, first backend,
    the compiled pipeline where there is numba): what fewer points per camera buy.
    ``actions``: every cell's policy (:data:`ACTIONS`).
    """
    for mode in obs_modes:
        if mode not in OBS_MODES:
            raise ValueError(f"unknown obs_mode {mode!r} (available: {', '.join(OBS_MODES)})")
    backends = tuple(backends) if backends is not None else available_backends()
    for backend in backends:
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r} (available: {', '.join(BACKENDS)})")
    if not backends:
        raise ValueError("backends must name at least one of numba, numpy")

    def per_backend(mode, all_backends=True):
        if mode not in VISION_MODES:
            return [{}]
        out = [{"backend": k} for k in (backends if all_backends else backends[:1])]
        if mode == "segmented" and all_backends and "numba" in backends:
            out.insert(1, {"backend": "numba", "pipeline": "numpy"})       # sensor.compiled_pipeline: 0
        return out
    for name, values in (("worlds", worlds), ("followers", followers), ("follower_worlds", [follower_worlds])):
        if not values or any(int(v) < 1 for v in values):
            raise ValueError(f"{name} must be integers >= 1, got {list(values)!r}")
    if any(int(k) < 1 for k in points):
        raise ValueError(f"points must be integers >= 1, got {list(points)!r}")
    if actions not in ACTIONS:
        raise ValueError(f"unknown actions {actions!r} (available: {', '.join(ACTIONS)})")
    b = asdict(budget)
    ours = {"threads": int(threads)}          # the compiled kernels' threads (OMNIFORM_ENV_THREADS) of our cells
    base = benchmark_scenario(scenario, budget)
    have = peers_available() if peers else {"mpe2": False, "vmas": False}
    skipped = [] if peers else ["peers: skipped (--no-peers)"]
    if peers:
        skipped += [f"{lib}: not installed, its cells are skipped ({BENCH_EXTRA})" for lib, ok in have.items()
                    if not ok]
    name = base["name"]
    specs = [dict(group="single", kind="formation_env", name=name, obs_mode=m, num_worlds=1, scenario=base,
                  budget=b, **ours, **k) for m in obs_modes for k in per_backend(m)]
    if have["mpe2"]:
        specs.append(dict(group="peer", kind="mpe2", name=MPE2_ENV, obs_mode=None, num_worlds=1, budget=b,
                          max_cycles=budget.episode_steps + 2))
    for W in worlds:
        specs += [dict(group="batch", kind="formation_batch", name=name, obs_mode=m, num_worlds=int(W),
                       scenario=base, budget=b, **ours, **k) for m in obs_modes for k in per_backend(m)]
        if vec_env:
            specs += [dict(group="vec_env", kind="sb3_vec_env", name=name, obs_mode=m, num_worlds=int(W),
                           scenario=base, budget=b, torch_threads=torch_threads, **ours, **k)
                      for m in obs_modes for k in per_backend(m, all_backends=False)]
        if have["vmas"]:
            specs += [dict(group="peer", kind="vmas", name=s, obs_mode=None, num_worlds=int(W), budget=b,
                           torch_threads=torch_threads) for s in VMAS_SCENARIOS]
    for K in points:
        fewer = copy.deepcopy(base)
        fewer.setdefault("sensor", {})["max_features"] = int(K)
        specs += [dict(group="points", kind="formation_batch", name=f"{name} K={int(K)}", obs_mode=m,
                       num_worlds=int(max(worlds)), scenario=fewer, budget=b, **ours, **per_backend(m)[0])
                  for m in obs_modes if m in ("features", "segmented")]
    for F in followers:
        column = benchmark_scenario(column_scenario(int(F)), budget)
        specs += [dict(group="followers", kind="formation_batch", name=column["name"], obs_mode=m,
                       num_worlds=int(follower_worlds), num_followers=int(F), scenario=column, budget=b, **ours,
                       **k)
                  for m in obs_modes for k in per_backend(m, all_backends=False)]
    for spec in specs:
        spec["actions"] = actions
    return specs, skipped


def parts_specs(specs: list[dict]) -> list[dict]:
    """The cells that the ratios' vision figures come from, again with timers around each kernel (``--parts``).

    The single env and the largest batch, in ``features`` (numba) and ``segmented`` (numba, the
    compiled pipeline), where the run has them; each is a separate run of the same cell, so the
    timers do not touch the figures of the table.
    """
    ours = [s for s in specs if s["group"] in ("single", "batch") and s.get("backend")
            and get_backend(s["backend"]).compiled
            and s["obs_mode"] in VISION_MODES and not s.get("pipeline")]
    big = max((s["num_worlds"] for s in ours if s["kind"] == "formation_batch"), default=None)
    return [dict(s, group="parts", parts=True) for s in ours
            if s["kind"] == "formation_env" or s["num_worlds"] == big]


def format_parts(cells: list[dict]) -> str:
    """Where a step's time goes in each parts cell: per step and per camera, largest first."""
    lines = ["", "where a step's time goes (--parts: each cell run again with timers around every compiled "
             "kernel; us per step, and per camera = per step / (W x followers)):"]
    for c in cells:
        head = f"  {c['kind']} {c['obs_mode']} [{cell_label(c)}] W={c['num_worlds']}"
        if "error" in c:
            lines.append(f"{head}: {c['error']}")
            continue
        cameras = c["num_worlds"] * c["agents_per_world"]
        step_us = 1e6 / c["batch_steps_per_s"]
        lines.append(f"{head}: {step_us:,.1f} us per step, {step_us / cameras:.2f} us per camera "
                     f"(timers included)")
        parts = sorted(c["parts_us_per_step"].items(), key=lambda kv: -kv[1])
        small = [(k, us) for k, us in parts if us < 0.02 * step_us and not k.startswith("rest")]
        if len(small) > 1:                      # the kernels under 2 % of the step, in one line
            parts = [kv for kv in parts if kv not in small] + [(f"{len(small)} other kernels",
                                                                sum(us for _, us in small))]
        for key, us in parts:
            lines.append(f"    {key:<34} {us:12,.1f} us  {us / cameras:9.2f} us/camera")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- ratios and the table


def _matching(cells: list[dict], **match):
    """The cells that ran (no error) with every ``key == value`` of ``match``, in run order."""
    return (c for c in cells if "error" not in c and all(c.get(k) == v for k, v in match.items()))


def _find(cells: list[dict], **match) -> dict | None:
    return next(_matching(cells, **match), None)


def _fastest(cells: list[dict], **match) -> dict | None:
    """The cell with the most env-steps/s among those matching (every sensor backend and pipeline)."""
    return max(_matching(cells, **match), key=lambda c: c["env_steps_per_s"], default=None)


def cell_label(cell: dict) -> str:
    """The sensor column: backend, and ``/np`` for the NumPy pipeline on the compiled sensor."""
    return (cell.get("backend") or "-") + ("/np" if cell.get("pipeline") == "numpy" else "")


SMALL_BATCH = 32
SPEED_TARGETS = {"single_segmented": 2.0, "single_features": 3.0, "batch_segmented": 0.5, "batch_features": 1.0,
                 f"batch{SMALL_BATCH}_segmented": 1.0}
"""The project's speed targets, as ratios to the peer in the same run: one env against mpe2
``simple_spread``, W = 1024 and W = 32 worlds against VMAS ``navigation`` at the same W."""


def batch_target(mode: str, worlds: int, big_world: int) -> float | None:
    """The :data:`SPEED_TARGETS` ratio of :class:`FormationBatch` in ``mode`` at ``worlds`` against VMAS
    ``navigation`` (``big_world``: the run's largest W, where the W = 1024 targets apply); None where none."""
    return SPEED_TARGETS.get(f"batch_{mode}" if worlds == big_world else f"batch{worlds}_{mode}")


def ratios(cells: list[dict], scenario_name: str, big_world: int = 1024) -> dict[str, dict]:
    """The comparisons the project's speed targets are stated in; ``value`` is None where a cell is missing."""
    out = {}
    present = {c.get("backend") for c in cells if c.get("backend")}
    best = next((k for k in BACKENDS if k in present), None)     # vision cells: the fastest backend run

    def entry(key, what, value, op, target):
        met = None if value is None else {">=": value >= target, "<=": value <= target, "<": value < target}[op]
        out[key] = {"what": what, "value": value, "op": op, "target": target, "met": met}

    def ratio(key, what, num, den, field, target, op=">="):
        entry(key, what, num[field] / den[field] if num and den else None, op, target)

    def label(cell):
        return f" [{cell_label(cell)}]" if cell else ""

    mpe2 = _find(cells, kind="mpe2", name=MPE2_ENV)
    for mode in ("segmented", "features"):
        cell = _fastest(cells, group="single", obs_mode=mode, name=scenario_name)
        ratio(f"single_{mode}_vs_mpe2", f"single FormationEnv {mode}{label(cell)} / mpe2 {MPE2_ENV}, env-steps/s",
              cell, mpe2, "env_steps_per_s", SPEED_TARGETS[f"single_{mode}"])
    for worlds, modes in ((big_world, ("segmented", "features")), (SMALL_BATCH, ("segmented",))):
        nav = _find(cells, kind="vmas", name="navigation", num_worlds=worlds)
        for mode in modes:
            cell = _fastest(cells, group="batch", obs_mode=mode, num_worlds=worlds)
            ratio(f"batch{worlds}_{mode}_vs_vmas_navigation",
                  f"FormationBatch W={worlds} {mode}{label(cell)} / VMAS navigation W={worlds}, env-steps/s",
                  cell, nav, "env_steps_per_s", batch_target(mode, worlds, big_world))
    ratio(f"batch{big_world}_oracle_vs_vmas_simple_spread",
          f"FormationBatch W={big_world} oracle / VMAS simple_spread W={big_world}, env-steps/s",
          _find(cells, group="batch", obs_mode="oracle", num_worlds=big_world),
          _find(cells, kind="vmas", name="simple_spread", num_worlds=big_world), "env_steps_per_s", 2.0)
    seg = _fastest(cells, group="batch", obs_mode="segmented", num_worlds=big_world)
    per_world = f"{seg['net_rss_per_world_mb']:.2f} MB" if seg else "n/a"
    entry(f"batch{big_world}_segmented_peak_rss_gb",
          f"peak RSS of FormationBatch W={big_world} segmented{label(seg)} [GB] (net per world {per_world})",
          seg["peak_rss_mb"] / 1024 if seg else None, "<=", 1.0)
    fol = sorted((c for c in cells if c.get("group") == "followers" and c.get("obs_mode") == "segmented"
                  and c.get("backend") == best and "error" not in c), key=lambda c: c["num_followers"])
    few, many = (fol[0], fol[-1]) if len(fol) >= 2 else (None, None)
    span = f"{few['num_followers']} / at {many['num_followers']}" if few else "the fewest / at the most"
    ratio("segmented_follower_scaling", f"segmented follower-steps/s at {span} followers",
          few, many, "agent_steps_per_s", 2.0, op="<")
    return out


_FRONTS = {"formation_env": "FormationEnv", "formation_batch": "FormationBatch", "sb3_vec_env": "SB3VecEnv",
           "mpe2": "mpe2", "vmas": "vmas"}


def _g(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def format_table(results: dict) -> str:
    """The printed report: settings line, one row per cell, skipped lines, ratios."""
    s = results["settings"]
    b = s["budget"]
    lines = [f"{s.get('policy', 'zero actions')}, terminations off, reset off the clock every "
             f"{b['episode_steps']} steps; each cell in "
             f"a fresh process; warm-up <= {b['warmup_steps']} steps or {b['warmup_seconds']} s, then <= "
             f"{b['max_steps']} steps or {b['max_seconds']} s; "
             f"kernel threads {s.get('threads', 1)}, torch threads {s['torch_threads']}; "
             f"{results['machine']['cpus']} CPUs",
             f"{'group':<9} {'environment':<34} {'mode':<9} {'sensor':<8} {'W':>5} {'agents':>6} {'env-steps/s':>12} "
             f"{'agent-steps/s':>14} {'peak MB':>8} {'net MB':>8} {'MB/world':>9} {'reset s':>8} {'steps':>6} "
             f"{'in view':>7}"]
    for c in results["cells"]:
        head = (f"{c['group']:<9} {_FRONTS[c['kind']] + ' ' + c['name']:<34} {c.get('obs_mode') or '-':<9} "
                f"{cell_label(c):<8} {c['num_worlds']:>5} ")
        if "error" in c:
            lines.append(head + f"{c.get('num_followers', '-'):>6} error: {c['error']}")
            continue
        lines.append(head + f"{c['agents_per_world']:>6} {c['env_steps_per_s']:>12,.0f} "
                     f"{c['agent_steps_per_s']:>14,.0f} {c['peak_rss_mb']:>8,.0f} {c['net_rss_mb']:>8,.1f} "
                     f"{c['net_rss_per_world_mb']:>9.3g} {c['reset_s']:>8.3f} {c['steps']:>6} "
                     f"{_g(c.get('in_view'), '.2f'):>7}")
    lines += results["skipped"]
    lines.append("ratios (target):")
    for r in results["ratios"].values():
        verdict = "n/a" if r["value"] is None else ("met" if r["met"] else "not met")
        value = "n/a" if r["value"] is None else f"{r['value']:.4g}"
        lines.append(f"  {r['what']}: {value} (target {r['op']} {r['target']:g}: {verdict})")
    fewer = [c for c in results["cells"] if c["group"] == "points" and "error" not in c]
    if fewer:
        lines.append("fewer points per camera (sensor.max_features K; the observation changes, so not a target):")
        for c in fewer:
            nav = _find(results["cells"], kind="vmas", name="navigation", num_worlds=c["num_worlds"])
            versus = f": {c['env_steps_per_s'] / nav['env_steps_per_s']:.3g} x VMAS navigation" if nav else ""
            lines.append(f"  FormationBatch W={c['num_worlds']} {c['obs_mode']} [{cell_label(c)}] {c['name']}: "
                         f"{c['env_steps_per_s']:,.0f} env-steps/s{versus}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- machine, PPO, the run


def machine_info() -> dict:
    """Where the figures were measured: CPUs, platform, library versions, BLAS and thread settings."""
    versions = {}
    for dist in ("numpy", "torch", "gymnasium", "pettingzoo", "mpe2", "vmas", "stable-baselines3"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        blas = {k: blas.get(k) for k in ("name", "version")}
    except Exception:  # numpy < 1.26 has no dict mode
        blas = None
    threads = {k: v for k, v in os.environ.items()
               if k.startswith(("OPENBLAS", "OMP_", "MKL_", "NUMEXPR", "VECLIB", "BLIS", "NUMBA", "OMNIFORM_ENV"))}
    info = {"python": platform.python_version(), "platform": platform.platform(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "versions": versions, "blas": blas, "thread_env": threads,
            "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}
    if hasattr(os, "sched_getaffinity"):
        info["cpus_usable"] = len(os.sched_getaffinity(0))
    with contextlib.suppress(OSError, ValueError, IndexError):
        total = next(line for line in Path("/proc/meminfo").read_text().splitlines() if line.startswith("MemTotal"))
        info["memory_gb"] = int(total.split()[1]) / 2**20
    return info


def time_ppo(scenario: str, threads: int, timesteps: int) -> float:
    """End-to-end PPO follower-steps per second with ``threads`` torch threads."""
    from ..rl.training import build_model, load_train_config, make_training_env

    cfg = load_train_config(scenario, overrides={"torch_threads": threads})
    venv = make_training_env(cfg)
    model = build_model(cfg, venv)
    start = time.perf_counter()
    model.learn(timesteps)
    return model.num_timesteps / (time.perf_counter() - start)


def run_benchmark(*, scenario: str = "random_leader", obs_modes=OBS_MODES, worlds=(1, 32, 1024),
                  followers=(2, 8, 32), follower_worlds: int = 1, peers: bool = True, vec_env: bool = False,
                  torch_threads: int = 1, budget: Budget = Budget(), ppo_timesteps: int = 0,
                  cell_timeout_s: float = 900.0, memory_limit_gb: float | None = 16.0,
                  backends=None, threads: int = 1, parts: bool = False, points=(), actions: str = "zero",
                  progress=print) -> dict:
    """Measure every cell of :func:`cell_specs` in its own process; returns settings, machine, cells, ratios.

    ``parts``: also run the cells of :func:`parts_specs` (``results["parts"]``).
    """
    settings = dict(scenario=scenario, obs_modes=list(obs_modes), worlds=[int(w) for w in worlds],
                    followers=[int(f) for f in followers], follower_worlds=int(follower_worlds), peers=peers,
                    vec_env=vec_env, torch_threads=int(torch_threads), threads=int(threads), budget=asdict(budget),
                    ppo_timesteps=ppo_timesteps, cell_timeout_s=cell_timeout_s, memory_limit_gb=memory_limit_gb,
                    policy=f"{actions} actions", terminations="off", parts=parts, points=[int(k) for k in points],
                    backends=list(backends) if backends is not None else list(available_backends()))
    specs, skipped = cell_specs(scenario=scenario, obs_modes=obs_modes, worlds=worlds, followers=followers,
                                follower_worlds=follower_worlds, peers=peers, vec_env=vec_env,
                                torch_threads=torch_threads, budget=budget, backends=settings["backends"],
                                threads=threads, points=points, actions=actions)
    settings["scenarios"] = {s["name"]: s["scenario"] for s in specs if "scenario" in s}
    machine = machine_info()
    cells, part_specs = [], parts_specs(specs) if parts else []
    for i, spec in enumerate(specs + part_specs):
        cell = run_cell(spec, timeout_s=cell_timeout_s, memory_limit_gb=memory_limit_gb)
        cells.append(cell)
        if progress:
            what = (f"{spec['group']} {spec['kind']} {spec['name']} {spec.get('obs_mode') or ''} "
                    f"{spec.get('backend') or ''} W={spec['num_worlds']}")
            figure = cell.get("error") or f"{cell['env_steps_per_s']:,.0f} env-steps/s, {cell['peak_rss_mb']:.0f} MB"
            progress(f"[{i + 1}/{len(specs) + len(part_specs)}] {what}: {figure}")
    cells, part_cells = cells[:len(specs)], cells[len(specs):]
    results = {"settings": settings, "machine": machine, "cells": cells, "skipped": skipped,
               "ratios": ratios(cells, load_scenario(scenario).name, max(int(w) for w in worlds))}
    if parts:
        results["parts"] = part_cells
    if ppo_timesteps:
        results["ppo"] = {f"threads_{t}": time_ppo(scenario, t, ppo_timesteps) for t in (1, 2)}
    return results


def image_cells(scenario: str = "random_leader", seconds: float = 3.0, render_worlds: int = 512,
                image_worlds: int = 32) -> list[dict]:
    """The camera-image figures (``--images``): batched render speed at 128 x 128, image-mode env-steps/s.

    ``render``: :class:`~omniform_env.vision.render.ImageRenderer` on ``render_worlds``
    worlds' reset poses, camera frames/s, NumPy (nearest texel) and, with OpenCV,
    ``cv2.remap`` (bilinear); ``env``: FormationBatch in the ``image`` mode at
    ``image_worlds`` worlds and ``image_segmented`` at one world, zero actions,
    terminations off, reset every 100 steps outside the clock. Each figure is timed
    for about ``seconds`` in this process.
    """
    from ..sim.world import FormationWorld
    from ..vision.render import ImageRenderer

    sc = load_scenario(scenario)
    out = []
    world = FormationWorld(sc, render_worlds)
    world.reset([np.random.default_rng(i) for i in range(render_worlds)])
    for interpolation in ("nearest", "bilinear"):
        if interpolation == "bilinear" and importlib.util.find_spec("cv2") is None:
            continue
        renderer = ImageRenderer(sc, world.follower_index, 128, interpolation=interpolation)
        images = renderer.render(world.poses)
        n, start = 0, time.perf_counter()
        while n == 0 or time.perf_counter() - start < seconds:
            renderer.render(world.poses, out=images)
            n += 1
        elapsed = time.perf_counter() - start
        out.append({"what": f"render 128x128, {interpolation} floor", "num_worlds": render_worlds,
                    "cameras": images.shape[0] * images.shape[1],
                    "frames_per_s": n * images.shape[0] * images.shape[1] / elapsed})
    off = {"termination": {"lost": False, "collision": False}}
    for mode, W in (("image", image_worlds), ("image_segmented", 1)):
        if mode == "image_segmented" and importlib.util.find_spec("cv2") is None:
            continue
        batch = FormationBatch(scenario, W, mode, **off)
        batch.reset(seed=0)
        zeros = np.zeros((W, batch.num_followers, 2))
        n, elapsed = 0, 0.0
        while n == 0 or elapsed < seconds:
            if n % 100 == 99:
                batch.reset()
            t0 = time.perf_counter()
            batch.step(zeros)
            elapsed += time.perf_counter() - t0
            n += 1
        out.append({"what": f"FormationBatch {mode}", "num_worlds": W, "env_steps_per_s": n * W / elapsed})
    return out


def format_image_cells(cells: list[dict]) -> str:
    lines = ["", "camera images (--images):"]
    for c in cells:
        figure = (f"{c['frames_per_s']:,.0f} camera frames/s ({c['cameras']} cameras)" if "frames_per_s" in c
                  else f"{c['env_steps_per_s']:,.1f} env-steps/s")
        lines.append(f"  {c['what']:<40} W={c['num_worlds']:<5} {figure}")
    return "\n".join(lines)


def interleave(runs: dict, rounds: int, seconds: float = 0.5, episode_steps: int = 100,
               clock=time.process_time) -> dict:
    """Step rates of ``runs`` (name -> ``(reset, step)``) measured in turns in one process, and their ratios.

    Each of ``rounds`` rounds gives every run, in order, at least ``seconds`` of ``clock`` (CPU time)
    of stepping. A run's episodes are ``episode_steps`` steps long, each reset off the clock, and
    go on across rounds (a round may end inside one), so a run whose step is long (a large batch)
    needs no whole episode per round. On a machine whose speed drifts between the benchmark's
    cells (a fresh process each, one after the other), a ratio of two rates taken in the same
    round sees the same machine. Returns the per-round rates, and for each name but the last the
    median over rounds of its rate over the last one's, with the range.
    """
    rates = {name: [] for name in runs}
    left = dict.fromkeys(runs, 0)                          # steps left in each run's episode
    for _ in range(rounds):
        for name, (reset, step) in runs.items():
            steps, spent = 0, 0.0
            while spent < seconds:
                if left[name] == 0:
                    reset()
                    left[name] = episode_steps
                t0 = clock()
                while left[name] > 0:
                    step()
                    steps += 1
                    left[name] -= 1
                    if spent + (clock() - t0) >= seconds:
                        break
                spent += clock() - t0
            rates[name].append(steps / spent)
    names = list(runs)
    base = np.array(rates[names[-1]])
    ratios = {name: np.array(rates[name]) / base for name in names[:-1]}
    return {"rounds": rounds, "seconds": seconds, "episode_steps": episode_steps, "rates": rates,
            "against": names[-1],
            "median_ratio": {name: float(np.median(r)) for name, r in ratios.items()},
            "ratio_range": {name: [float(r.min()), float(r.max())] for name, r in ratios.items()}}


def _warm_runs(picked: list[tuple[str, dict]], episode_steps: int, warm_steps: int) -> dict:
    """``name -> (reset, step)`` of the cells ``picked``, each built, compiled and warm before the first round."""
    runs = {}
    for name, spec in picked:
        reset, step, *_ = _build(spec)
        for i in range(warm_steps):
            if i % episode_steps == 0:
                reset()
            step()
        runs[name] = (reset, step)
    return runs


def _vision_cells(specs: list[dict], group: str, **match) -> list[tuple[str, dict]]:
    """The first backend's ``features`` and ``segmented`` cells of ``group`` (the compiled pipeline where numba)."""
    picked = {}
    for spec in specs:
        if spec["group"] == group and spec.get("obs_mode") in ("features", "segmented") and not spec.get("pipeline") \
                and all(spec.get(k) == v for k, v in match.items()) and spec["obs_mode"] not in picked:
            picked[spec["obs_mode"]] = spec
    return [(f"{group} {mode} [{cell_label(spec)}]" + (f" W={spec['num_worlds']}" if group == "batch" else ""),
             spec) for mode, spec in picked.items()]


def interleaved_single_env(scenario: str, rounds: int, budget: Budget, backends=None) -> dict:
    """:func:`interleave` of the single env in ``features`` and ``segmented`` (the first backend) and mpe2."""
    specs, _ = cell_specs(scenario=scenario, obs_modes=("features", "segmented"), worlds=(1,), followers=(2,),
                          budget=budget, backends=backends)
    mpe2 = next((spec for spec in specs if spec["kind"] == "mpe2"), None)
    if mpe2 is None:
        raise ValueError("--interleaved compares with mpe2: pip install 'omniform_env[bench]'")
    ours = _vision_cells(specs, "single")
    runs = _warm_runs([*ours, (f"mpe2 {MPE2_ENV}", mpe2)], budget.episode_steps, 2 * budget.episode_steps)
    result = interleave(runs, rounds, episode_steps=budget.episode_steps)
    result["targets"] = {name: SPEED_TARGETS[f"single_{spec['obs_mode']}"] for name, spec in ours}
    return result


def interleaved_batch(scenario: str, worlds: int, rounds: int, budget: Budget, backends=None,
                      seconds: float = 1.0, big_world: int = 1024) -> dict:
    """:func:`interleave` of :class:`FormationBatch` at ``worlds`` in ``features`` and ``segmented`` (the first
    backend) and VMAS ``navigation`` at the same W: the batch targets' ratios, in turns.

    A step at W = 1024 is tens of milliseconds, so each run warms up for a few steps only and a
    round gives each ``seconds`` of CPU time (episodes of ``budget.episode_steps`` go on across rounds).
    ``big_world``: the run's largest W (:func:`batch_target`).
    """
    specs, _ = cell_specs(scenario=scenario, obs_modes=("features", "segmented"), worlds=(worlds,), followers=(2,),
                          budget=budget, backends=backends)
    nav = next((spec for spec in specs if spec["kind"] == "vmas" and spec["name"] == "navigation"), None)
    if nav is None:
        raise ValueError("--interleaved compares with VMAS: pip install 'omniform_env[bench]'")
    ours = _vision_cells(specs, "batch", num_worlds=worlds)
    runs = _warm_runs([*ours, (f"VMAS navigation W={worlds}", nav)], budget.episode_steps, 5)
    result = interleave(runs, rounds, seconds=seconds, episode_steps=budget.episode_steps)
    targets = {name: batch_target(spec["obs_mode"], worlds, big_world) for name, spec in ours}
    result["targets"] = {name: t for name, t in targets.items() if t is not None}
    return result


def format_interleaved(result: dict) -> str:
    lines = [f"interleaved in one process ({result['rounds']} rounds of >= {result['seconds']:g} s CPU time each, "
             f"every run in turn; median of the rounds' ratios, range):"]
    for name, ratio in result["median_ratio"].items():
        low, high = result["ratio_range"][name]
        target = result.get("targets", {}).get(name)
        goal = "" if target is None else f"; target >= {target:g}: {'met' if ratio >= target else 'not met'}"
        lines.append(f"  {name} / {result['against']}, steps per CPU second: {ratio:.3g} ({low:.3g} - {high:.3g})"
                     f"{goal}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    parser = command_parser("benchmark", __doc__)
    parser.add_argument("--scenario", default="random_leader", help="scenario of the single and batch cells")
    parser.add_argument("--obs-mode", "--obs-modes", dest="obs_modes", nargs="+", default=list(OBS_MODES),
                        choices=OBS_MODES, help="observation modes to measure (default: all)")
    parser.add_argument("--worlds", type=positive_int, nargs="+", default=[1, 32, 1024], help="batch sizes W")
    parser.add_argument("--followers", type=positive_int, nargs="+", default=[2, 8, 32], help="column follower counts")
    parser.add_argument("--follower-worlds", type=positive_int, default=1, help="W of the follower-count cells")
    parser.add_argument("--actions", choices=ACTIONS, default="zero",
                        help="every cell's actions: zeros (the targets' policy) or uniform random draws")
    parser.add_argument("--points", type=positive_int, nargs="*", default=[64, 128],
                        help="K (sensor.max_features) of extra features/segmented cells at the largest W "
                             "(none: skip them)")
    parser.add_argument("--quick", action="store_true", help=f"shorter time boxes ({asdict(QUICK)})")
    parser.add_argument("--steps", type=positive_int, default=None, help="most timed steps per cell")
    parser.add_argument("--seconds", type=positive_float, default=None, help="most timed seconds per cell")
    parser.add_argument("--warmup-steps", type=nonnegative_int, default=None)
    parser.add_argument("--warmup-seconds", type=nonnegative_float, default=None)
    parser.add_argument("--episode-steps", type=positive_int, default=None, help="steps between (untimed) resets")
    parser.add_argument("--no-peers", action="store_true", help="skip mpe2 and VMAS")
    parser.add_argument("--vec-env", action="store_true", help="also time the SB3 adapter")
    parser.add_argument("--threads", type=positive_int, default=1,
                        help="threads of this package's compiled kernels (OMNIFORM_ENV_THREADS) in its cells")
    parser.add_argument("--torch-threads", type=positive_int, default=None,
                        help="torch threads of the VMAS and SB3 cells (default: --threads)")
    parser.add_argument("--cell-timeout", type=positive_float, default=900.0, help="seconds before a cell is abandoned")
    parser.add_argument("--memory-limit-gb", type=nonnegative_float, default=16.0,
                        help="address-space limit of each cell's process (0: none)")
    parser.add_argument("--backends", nargs="+", default=None, choices=BACKENDS,
                        help="sensor backends of the vision cells (default: every installed one)")
    parser.add_argument("--parts", action="store_true",
                        help="also run the vision cells of the ratios again with timers around each compiled kernel")
    parser.add_argument("--ppo", action="store_true", help="also time PPO end to end")
    parser.add_argument("--ppo-timesteps", type=positive_int, default=65536)
    parser.add_argument("--interleaved", type=nonnegative_int, default=0, metavar="ROUNDS",
                        help="also time the single env (features, segmented) and mpe2 in turns in this process, "
                             "ROUNDS rounds, then the batch at W = 32 and the largest W against VMAS "
                             "navigation: the targets' ratios where the machine's speed drifts between cells")
    parser.add_argument("--out", type=Path, default=None, help="folder for results.json and table.txt")
    parser.add_argument("--images", action="store_true",
                        help="also time the camera renderer (128 x 128, batched) and the image modes (image_cells)")
    parser.add_argument("--images-only", action="store_true", help="only the --images figures")
    parser.add_argument("--cell", default=None, help=argparse.SUPPRESS)  # child side of run_cell
    args = parser.parse_args(argv)
    limit = args.memory_limit_gb or None
    if args.cell is not None:
        sys.exit(_cell_main(args.cell, limit))
    if args.images_only:
        cells = image_cells(args.scenario)
        table = format_image_cells(cells)
        print(table)
        results = {"images": cells, "machine": machine_info(), "settings": {"command": " ".join(
            ["python", "-m", "omniform_env", "benchmark", *(sys.argv[1:] if argv is None else argv)])}}
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "results.json").write_text(json.dumps(results, indent=2))
            (args.out / "table.txt").write_text(table + "\n")
        return results
    base = QUICK if args.quick else Budget()
    budget = Budget(max_steps=args.steps or base.max_steps, max_seconds=args.seconds or base.max_seconds,
                    warmup_steps=args.warmup_steps or base.warmup_steps,
                    warmup_seconds=args.warmup_seconds or base.warmup_seconds,
                    episode_steps=args.episode_steps or base.episode_steps)
    results = run_benchmark(scenario=args.scenario, obs_modes=args.obs_modes, worlds=args.worlds,
                            followers=args.followers, follower_worlds=args.follower_worlds,
                            peers=not args.no_peers, vec_env=args.vec_env,
                            torch_threads=args.torch_threads or args.threads, threads=args.threads,
                            budget=budget, ppo_timesteps=args.ppo_timesteps if args.ppo else 0,
                            cell_timeout_s=args.cell_timeout, memory_limit_gb=limit, backends=args.backends,
                            parts=args.parts, points=args.points, actions=args.actions)
    results["settings"].update(quick=args.quick, command=" ".join(
        ["python", "-m", "omniform_env", "benchmark", *(sys.argv[1:] if argv is None else argv)]))
    table = format_table(results)
    if "ppo" in results:
        table += "\n" + "\n".join(f"PPO end to end, {k.split('_')[1]} torch thread(s): {v:,.0f} follower-steps/s"
                                  for k, v in results["ppo"].items())
    if "parts" in results:
        table += "\n" + format_parts(results["parts"])
    if args.images:
        results["images"] = image_cells(args.scenario)
        table += "\n" + format_image_cells(results["images"])
    if args.interleaved:
        results["interleaved"] = interleaved_single_env(args.scenario, args.interleaved, budget, args.backends)
        table += "\n" + format_interleaved(results["interleaved"])
        # the batch targets' ratios in turns too: W = 32 and the largest W of the run
        for W in sorted({SMALL_BATCH, max(args.worlds)} & set(args.worlds)):
            results[f"interleaved_batch{W}"] = interleaved_batch(args.scenario, W, args.interleaved, budget,
                                                                 args.backends, big_world=max(args.worlds))
            table += "\n" + format_interleaved(results[f"interleaved_batch{W}"])
    print(table)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "results.json").write_text(json.dumps(results, indent=2))
        (args.out / "table.txt").write_text(table + "\n")
        print(f"wrote {args.out / 'results.json'} and table.txt")
    return results


if __name__ == "__main__":
    sys.exit(run(main))
