"""The RL adapters under their first name: ``omniform_env.wrappers`` is :mod:`omniform_env.rl`.

Kept so that ``from omniform_env.wrappers import SB3VecEnv`` (and the other
adapters) keep working; new code imports :mod:`omniform_env.rl`.
"""

from . import rl

__all__ = list(rl.__all__)


def __getattr__(name: str):
    if name in rl.__all__:
        return getattr(rl, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
