"""PettingZoo-style task modules: ``env()``, ``parallel_env()`` and ``raw_env()`` per shipped scenario.

As in PettingZoo's own families (``from pettingzoo.mpe import simple_spread_v3``)::

    from omniform_env.env.tasks import random_leader_v0

    par = random_leader_v0.parallel_env(obs_mode="segmented")   # FormationEnv, the parallel API
    aec = random_leader_v0.env()                                # AEC: parallel_to_aec, order enforced
    raw = random_leader_v0.raw_env()                            # AEC without the order-enforcing wrapper

One module per registered id (``RandomLeader-v0`` -> ``random_leader_v0``, the scenario's name
and the id's version); the keywords are those of :class:`~omniform_env.env.parallel.FormationEnv`
(``obs_mode``, ``render_mode``, scenario overrides). :data:`TASK_MODULES` lists them.
"""

from __future__ import annotations

import sys
from types import ModuleType
from typing import Any

from .registration import TASKS

__all__ = ["TASK_MODULES", "task_module"]


def task_module(task_id: str) -> ModuleType:
    """The module of the registered ``task_id`` (``"RandomLeader-v0"``) with ``env``, ``parallel_env``, ``raw_env``."""
    if task_id not in TASKS:
        raise ValueError(f"unknown task id {task_id!r} (ids: {', '.join(TASKS)})")
    scenario = TASKS[task_id]
    name = f"{scenario}_v{task_id.rpartition('-v')[2]}"
    module = ModuleType(f"{__name__}.{name}", f"The {task_id} task ({scenario!r}) in PettingZoo's module style.")

    def parallel_env(**kwargs: Any):
        """The :class:`~omniform_env.env.parallel.FormationEnv` of this task (parallel API)."""
        from .parallel import FormationEnv

        return FormationEnv(scenario, **kwargs)

    def raw_env(**kwargs: Any):
        """This task as an AEC env, without PettingZoo's order-enforcing wrapper."""
        from pettingzoo.utils.conversions import parallel_to_aec_wrapper

        return parallel_to_aec_wrapper(parallel_env(**kwargs))

    def env(**kwargs: Any):
        """This task as an AEC env (``parallel_to_aec``: the order-enforcing wrapper included)."""
        from pettingzoo.utils.conversions import parallel_to_aec

        return parallel_to_aec(parallel_env(**kwargs))

    for fn in (parallel_env, raw_env, env):
        fn.__module__ = module.__name__
        setattr(module, fn.__name__, fn)
    module.__all__ = ["env", "parallel_env", "raw_env"]
    return module


TASK_MODULES: dict[str, ModuleType] = {}
"""Module name (``random_leader_v0``) -> task module, one per registered id."""

for _tid in TASKS:
    _module = task_module(_tid)
    _short = _module.__name__.rpartition(".")[2]
    TASK_MODULES[_short] = _module
    globals()[_short] = _module
    sys.modules[_module.__name__] = _module      # ``import omniform_env.env.tasks.random_leader_v0`` works too
    __all__.append(_short)
