"""The sensor block's settings (:class:`SensorConfig`); they live with the scenario (``sim/sensor_config.py``).

The scenario validates its ``sensor`` block when it loads, so the declaration sits in the
simulator's layer; this module keeps the sensor's own import path.
"""

from ..sim.sensor_config import (
    FLAGS,
    NAMED_SETTINGS,
    PIXEL_ESTIMATE_NAMES,
    ROW_ORDER_NAMES,
    SENSOR_DEFAULTS,
    UPPER_BOUNDS,
    SensorConfig,
    point_size,
)

__all__ = ["SensorConfig", "SENSOR_DEFAULTS", "FLAGS", "PIXEL_ESTIMATE_NAMES", "ROW_ORDER_NAMES", "NAMED_SETTINGS",
           "UPPER_BOUNDS", "point_size"]
