"""The environment layer: observation layouts and modes, the batched core, the PettingZoo view, rendering, registration.

Imports :mod:`omniform_env.sim`, :mod:`omniform_env.vision` and
:mod:`omniform_env.perception`; nothing below imports it.
"""

from .batch import INFO_KEYS, FormationBatch, TaskSpec
from .layouts import HEADER_FIELDS, HEADER_SIZE, SUMMARY_FIELDS, SUMMARY_SIZE, summary_vector
from .modes import OBSERVATION_MODES, make_observation_model
from .parallel import FormationEnv

__all__ = ["TaskSpec", "FormationBatch", "INFO_KEYS", "FormationEnv", "OBSERVATION_MODES", "make_observation_model",
           "SUMMARY_FIELDS", "SUMMARY_SIZE", "HEADER_FIELDS", "HEADER_SIZE", "summary_vector"]
