"""The SuperSuit route to an SB3 VecEnv, with the no-dead-slot rule of :class:`~omniform_env.rl.vec_env.SB3VecEnv`.

SuperSuit and stable-baselines3 are imported where they are used (extras ``supersuit``, ``train``).
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import BaseParallelWrapper

from ..checks import check_integer, check_seed
from ..env.batch import TaskSpec
from ..env.parallel import FormationEnv
from ..extras import require
from ..sim.scenario import Scenario

__all__ = ["EndWorldOnTermination", "supersuit_vec_env"]


class EndWorldOnTermination(BaseParallelWrapper):
    """A ParallelEnv wrapper: when one follower terminates, the others end as truncated.

    Gives the SuperSuit route the same no-dead-slot rule as :class:`SB3VecEnv`
    (SuperSuit's ``MarkovVectorEnv`` otherwise needs ``black_death``), and sets
    ``infos[agent]["TimeLimit.truncated"]`` so that SB3 bootstraps truncations.
    """

    def __init__(self, env: FormationEnv):
        super().__init__(env)
        self.possible_agents = env.possible_agents
        self.metadata = env.metadata
        self.render_mode = env.render_mode

    @property
    def agents(self):
        return self.env.agents

    def step(self, actions):
        obs, rew, term, trunc, infos = self.env.step(actions)
        if any(term.values()):
            trunc = {a: trunc[a] or not term[a] for a in trunc}
            self.env.agents = []
            self.env.batch.end_episode()
        for a in infos:
            infos[a]["TimeLimit.truncated"] = bool(trunc[a] and not term[a])
        return obs, rew, term, trunc, infos


def supersuit_vec_env(scenario: str | Scenario | dict | TaskSpec = "random_leader", num_copies: int = 4,
                      obs_mode: str | None = None, **overrides: Any):
    """The SuperSuit route: PettingZoo env -> ``pettingzoo_env_to_vec_env_v1`` -> ``concat_vec_envs_v1``.

    Returns an SB3 VecEnv of ``num_copies * F`` slots. Two shims: the env is
    wrapped in :class:`EndWorldOnTermination` (no dead slots), and the result
    gets a working ``seed()`` (SuperSuit 3.11's ``ConcatVecEnv`` has none, so
    ``PPO(..., seed=s)`` raises ``AttributeError``): it seeds the next reset, copy
    ``i`` with ``s + i``.
    """
    num_copies = check_integer(num_copies, "num_copies", low=1)
    require("supersuit", "supersuit")
    require("stable_baselines3", "train")
    import supersuit as ss
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    class SeededSB3VecEnvWrapper(SB3VecEnvWrapper):
        def seed(self, seed=None):
            self._next_seed = check_seed(seed)
            return [seed] * self.num_envs

        def reset(self, seed=None, options=None):
            seed = seed if seed is not None else getattr(self, "_next_seed", None)
            self._next_seed = None
            observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
            return observations

    par = EndWorldOnTermination(FormationEnv(TaskSpec.of(scenario, obs_mode, **overrides)))
    vec = ss.pettingzoo_env_to_vec_env_v1(par)
    concat = ss.concat_vec_envs_v1(vec, num_copies, num_cpus=0, base_class="gymnasium")
    return SeededSB3VecEnvWrapper(concat)
