"""The simulator: validated scenarios and the batched world that integrates them.

Imports :mod:`omniform_env.geometry`; knows nothing of cameras' measurements or policies.
"""

from .scenario import Scenario, ScenarioError, load_scenario, scenario_files
from .world import TERMINATION_REASONS, FormationWorld

__all__ = ["Scenario", "ScenarioError", "load_scenario", "scenario_files", "FormationWorld", "TERMINATION_REASONS"]
