"""The RL layer: adapters over :class:`~omniform_env.env.batch.FormationBatch`, checkpoints and PPO training.

=================================  ==============================================================
Adapter                            What learns
=================================  ==============================================================
:class:`SB3VecEnv`                 one shared policy; one VecEnv slot per follower per world
:func:`supersuit_vec_env`          the same, built the SuperSuit way from the PettingZoo env
:class:`CentralisedFormationEnv`   one Gymnasium agent commands every follower (obs F*D, act 2F)
:class:`SingleFollowerEnv`         one follower learns; the others run the reference, eq. (13)
=================================  ==============================================================

The Gymnasium views are registered as ``gymnasium.make("omniform_env/<Task>-v0", view=...)``
(:mod:`omniform_env.env.registration`).

Checkpoints (:mod:`.checkpoints`) turn a trained model back into a harness
policy; :mod:`.training` trains PPO. This is the top layer: it imports
everything below it and nothing imports it.
"""

from .checkpoints import (
    SB3Policy,
    checkpoint_policy,
    convert_checkpoint,
    load_checkpoint,
    make_policy,
    save_checkpoint,
    shipped_policies,
)
from .supersuit import EndWorldOnTermination, supersuit_vec_env
from .vec_env import make_sb3_vec_env, residual_action
from .views import VIEWS, CentralisedFormationEnv, SingleFollowerEnv, single_agent_env

__all__ = ["SB3VecEnv", "make_sb3_vec_env", "residual_action", "EndWorldOnTermination", "supersuit_vec_env",
           "CentralisedFormationEnv", "SingleFollowerEnv", "single_agent_env", "VIEWS", "SB3Policy",
           "checkpoint_policy", "convert_checkpoint", "load_checkpoint", "make_policy", "save_checkpoint",
           "shipped_policies"]


def __getattr__(name: str):
    """``SB3VecEnv`` is built on first access (stable-baselines3 is optional)."""
    if name == "SB3VecEnv":
        from . import vec_env

        return vec_env.SB3VecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
