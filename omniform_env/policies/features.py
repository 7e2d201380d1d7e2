"""The features adapter: raw tracked points in, the summary layout out, through the perception pipeline.

A policy written against the summary layout (eq. 13 needs the followed robot's
pixel, flow and the own-motion estimate) runs on ``features`` observations by
putting this adapter in front of it. It is the same
:class:`~omniform_env.perception.tracker.VisionPipeline` that the
``segmented`` mode runs inside the environment, here run on the observation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..env.layouts import HEADER_FIELDS, HEADER_SIZE, features_size, summary_vector
from ..perception.tracker import VisionPipeline
from ..vision.config import SensorConfig, point_size

__all__ = ["FeaturesAdapter"]


class FeaturesAdapter:
    """``features`` observations ``(B, D)`` -> summary observations ``(B, 15)``, one tracker per row.

    Args:
        scenario: the :class:`~omniform_env.sim.scenario.Scenario` the
            observations come from (its ``sensor`` block, ``z_ground`` and ``dt``).
        rng: seed of the pipeline's sample consensus.

    The trackers keep state between calls: row ``b`` of every call must be the
    same camera. :meth:`rows` keeps that mapping for a dict of live agents.
    """

    def __init__(self, scenario: Any, rng=0):
        self.config = SensorConfig.from_dict(scenario.sensor)
        self.size = features_size(self.config)
        self.pipeline = VisionPipeline(scenario.z_ground, scenario.dt, self.config, rng=rng,
                                       compiled=None if self.config.compiled_pipeline else False)
        self._agents: list[str] = []

    def reset(self) -> None:
        """Forget every tracker (the next observation carries the association cue)."""
        self.pipeline.resize(0)
        self._agents = []

    def __call__(self, obs) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64)
        if o.ndim != 2 or o.shape[-1] != self.size:
            raise ValueError(f"features observations must have shape (B, {self.size}) for this sensor, "
                             f"got {o.shape}")
        B = o.shape[0]
        head = o[:, :HEADER_SIZE]
        pts = o[:, HEADER_SIZE:].reshape(B, self.config.max_features, point_size(self.config))
        est = self.pipeline.update(pts, head[:, HEADER_FIELDS["frames"]][:, 0], head[:, HEADER_FIELDS["cue"]],
                                   head[:, HEADER_FIELDS["cue_valid"]][:, 0] > 0.5)
        return summary_vector(est["pixel"], est["flow"], est["own_motion"], head[:, HEADER_FIELDS["desired"]],
                              est["leader_term"], est["valid"], head[:, HEADER_FIELDS["last_command"]])

    def rows(self, agents: Sequence[str], obs: np.ndarray) -> tuple[np.ndarray, list[int]]:
        """Place the live ``agents``' observations in their fixed tracker rows: ``(full (R, D), rows)``.

        The first call of an episode (or one with an agent not seen before) fixes the rows.
        """
        if any(a not in self._agents for a in agents):
            self._agents = list(agents)
            self.pipeline.resize(len(agents))
        rows = [self._agents.index(a) for a in agents]
        full = np.zeros((len(self._agents), obs.shape[-1]), dtype=obs.dtype)
        full[rows] = obs
        return full, rows
