"""Simulated vision: the sensor's settings, counter-based noise, the scene and the feature tracker.

Imports :mod:`omniform_env.geometry` and :mod:`omniform_env.sim`'s world (read
only, to know where the robots are); what it returns is only what a camera measures.
"""

from .config import SENSOR_DEFAULTS, SensorConfig, point_size
from .sensor import FeatureSensor

__all__ = ["SENSOR_DEFAULTS", "SensorConfig", "FeatureSensor", "point_size"]
