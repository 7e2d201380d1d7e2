"""The scene each camera looks at: procedurally textured floor and points on every robot's footprint.

Floor features: one jittered point per cell of a square grid, the jitter hashed
from the cell index (:mod:`.noise`), so the floor is the same wherever the
robots drive and nothing is stored. Robot points: a fixed sunflower pattern in
the body frame at ground height.
"""

from __future__ import annotations

import numpy as np

from .noise import SENSOR_STREAMS, hash_keys, uniform_pair

__all__ = ["sunflower", "floor_features"]


def sunflower(n: int, radius: float) -> np.ndarray:
    """``n`` points spread evenly over a disk (Vogel's spiral), ``(n, 2)``."""
    j = np.arange(n) + 0.5
    r = radius * np.sqrt(j / n)
    a = j * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)


def floor_features(key: np.ndarray, cells: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """The floor feature of each grid cell: ``(position (..., 2) in world units, cell hash (...))``.

    ``key``: the world's key (uint64, broadcasting with ``cells[..., 0]``);
    ``cells``: integer cell indices ``(..., 2)``; ``cell``: the cell's side.
    The feature lies in its cell at a position hashed from (key, cell).
    """
    cell_hash = hash_keys(key, cells[..., 0], cells[..., 1])
    jx, jy = uniform_pair(SENSOR_STREAMS.word(cell_hash, "floor_jitter"))
    return (cells + np.stack([jx, jy], -1)) * cell, cell_hash
