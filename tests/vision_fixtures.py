"""Shared helpers of the vision tests (test_sensor.py, test_vision_modes.py)."""

from omniform_env.env import FormationBatch
from omniform_env.vision import point_size

EXACT = {"pixel_noise_px": 0.0, "quantization_px": 0.0, "outlier_fraction": 0.0, "dropout": 0.0}
"""A sensor without noise, quantisation, mismatches or drop-outs."""


def features_layout(cfg):
    """(K, numbers per point) of a features observation."""
    return cfg.max_features, point_size(cfg)


def vision_batch(mode="features", num_worlds=1, **sensor):
    """A reset v_formation batch in a vision mode, with ``sensor`` overrides."""
    b = FormationBatch("v_formation", num_worlds, mode, sensor=sensor)
    b.reset(seed=0)
    return b
