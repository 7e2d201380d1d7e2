"""One list of tasks, registered with PettingZoo and, for the single-agent views, Gymnasium.

Every task ``<Task>-v0`` of :data:`TASKS` is registered from the same list:
``pettingzoo.make("parallel", "omniform_env/<Task>-v0")`` (the multi-agent
:class:`~omniform_env.env.parallel.FormationEnv`), ``pettingzoo.make("aec", ...)`` (the same
through PettingZoo's ``parallel_to_aec``) and
``gymnasium.make("omniform_env/<Task>-v0", view="centralised" | "single_follower")``
(:mod:`omniform_env.rl.views`; ``centralised`` by default, ``learner=i`` picks the
learning follower of the ``single_follower`` view), with a vector entry point
(``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``, :mod:`omniform_env.rl.vector`).
Tools that take an id string and import a module first (rl_zoo3's ``--env``, ``gymnasium.make``
in a fresh process) take ``"omniform_env:omniform_env/<Task>-v0"``: Gymnasium imports
``omniform_env`` before it looks the id up. Each scenario also has a PettingZoo-style module
``omniform_env.env.tasks.<scenario>_v0`` with ``env()``, ``parallel_env()`` and ``raw_env()``.

An id fixes its scenario: ``scenario=`` is refused (use :func:`make` for another
one); every other keyword is a scenario override or an argument of the view. The
Gymnasium ids carry no ``max_episode_steps``: the views truncate at the loaded
scenario's ``duration`` themselves, so ``gymnasium.make(id, duration=80.0)`` runs
80 s (a fixed step count at registration would cut it at the shipped duration).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import pettingzoo

from ..sim.scenario import Scenario, ScenarioError, load_scenario, scenario_files
from .batch import TaskSpec

__all__ = ["TASKS", "NAMESPACE", "register_all", "make", "task_ids", "registered_scenario", "registered_env",
           "registered_aec_env"]

NAMESPACE = "omniform_env"


_SHIPPED: dict[str, Scenario] = {name: load_scenario(name) for name in scenario_files()}

TASKS: dict[str, str] = {sc.task_id: name for name, sc in _SHIPPED.items()}
"""Registered id (``VFormation-v0``) -> scenario name, one per shipped scenario file."""


def task_ids() -> list[str]:
    """Full PettingZoo ids, ``omniform_env/<Task>-v0``."""
    return [f"{NAMESPACE}/{tid}" for tid in TASKS]


def registered_scenario(task_id: str, kwargs: dict[str, Any]) -> str:
    """The scenario name of the registered ``task_id``; a ``scenario`` keyword beside it is an error."""
    if "scenario" in kwargs:
        raise ValueError(f"the registered id {NAMESPACE}/{task_id} runs scenario {TASKS[task_id]!r}; "
                         f"scenario={kwargs['scenario']!r} cannot replace it (use omniform_env.make(scenario, ...))")
    return TASKS[task_id]


def registered_env(task_id: str, **kwargs: Any):
    """Entry point of the PettingZoo ids: the :class:`~omniform_env.env.parallel.FormationEnv` of ``task_id``."""
    from .parallel import FormationEnv

    return FormationEnv(registered_scenario(task_id, kwargs), **kwargs)


def registered_aec_env(task_id: str, **kwargs: Any):
    """Entry point of ``pettingzoo.make("aec", id)``: the parallel env of ``task_id`` through ``parallel_to_aec``."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(registered_env(task_id, **kwargs))


def register_all() -> None:
    """Register every task with ``pettingzoo.register`` (``parallel`` and ``aec``) and ``gymnasium.register``.

    Idempotent. ``gymnasium.make_vec(id, num_envs, vectorization_mode="vector_entry_point")`` runs
    the ``num_envs`` worlds in one batch (:mod:`omniform_env.rl.vector`).
    """
    registered = set(pettingzoo.parallel_registry.keys()) if hasattr(pettingzoo, "parallel_registry") else set()
    registered_aec = set(pettingzoo.aec_registry.keys()) if hasattr(pettingzoo, "aec_registry") else set()
    for tid in TASKS:
        full = f"{NAMESPACE}/{tid}"
        if full not in registered:
            pettingzoo.register("parallel", full, entry_point="omniform_env.env.registration:registered_env",
                                kwargs={"task_id": tid})
        if full not in registered_aec:
            pettingzoo.register("aec", full, entry_point="omniform_env.env.registration:registered_aec_env",
                                kwargs={"task_id": tid})
        if full not in gymnasium.registry:
            gymnasium.register(full, entry_point="omniform_env.rl.views:registered_view",
                               vector_entry_point="omniform_env.rl.vector:registered_vector_view",
                               kwargs={"task_id": tid})


def make(scenario: str | Path | dict | Scenario | TaskSpec = "v_formation", **kwargs: Any):
    """Build a :class:`~omniform_env.env.parallel.FormationEnv`.

    ``scenario``: a shipped scenario name (``"v_formation"``), a registered id
    (``"VFormation-v0"`` or ``"omniform_env/VFormation-v0"``), a YAML path, a
    mapping, a Scenario or a :class:`~omniform_env.env.batch.TaskSpec`. ``kwargs``: ``obs_mode``,
    ``render_mode`` and scenario overrides; unknown names raise an error that names them.
    """
    from .parallel import FormationEnv

    if isinstance(scenario, str):
        key = scenario.removeprefix(f"{NAMESPACE}/")
        if key in TASKS:
            scenario = TASKS[key]
        elif key not in scenario_files() and not key.endswith((".yaml", ".yml")) and not Path(key).is_file():
            raise ScenarioError(f"unknown task {scenario!r} (scenarios: {', '.join(scenario_files())}; "
                                f"ids: {', '.join(task_ids())})")
    return FormationEnv(scenario, **kwargs)
