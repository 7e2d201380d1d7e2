"""omniform_env: omnidirectional vision-based formation control as a PettingZoo environment.

After ``import omniform_env`` every shipped scenario is registered:
``pettingzoo.make("parallel", "omniform_env/VFormation-v0")`` (or ``"aec"``),
``gymnasium.make`` / ``gymnasium.make_vec`` of the same id, or
``omniform_env.make("v_formation", **overrides)``.

The package is layered; each layer imports only those before it
(``docs/architecture.md``): :mod:`.numerics` -> :mod:`.geometry` -> :mod:`.sim`
-> :mod:`.vision` -> :mod:`.perception` -> :mod:`.env` -> :mod:`.policies` ->
:mod:`.evaluation` -> :mod:`.rl`.
"""

from .env import FormationBatch, FormationEnv
from .env.registration import make, register_all, task_ids
from .policies import FeedbackLinearizationPolicy
from .sim import Scenario, ScenarioError, load_scenario, scenario_files

__version__ = "0.1.0"

__all__ = [
    "FormationBatch",
    "FormationEnv",
    "FeedbackLinearizationPolicy",
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "make",
    "scenario_files",
    "task_ids",
]

register_all()
