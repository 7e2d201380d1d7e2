"""The scene each camera looks at: procedurally textured floor and points on every robot's footprint.

Floor features: one jittered point per cell of a square grid, the jitter hashed
from the cell index (:mod:`.noise`), so the floor is the same wherever the
robots drive and nothing is stored. Robot points: a fixed sunflower pattern in
the body frame at ground height.
"""

from __future__ import annotations

import numpy as np

__all__ = ["sunflower"]


def sunflower(n: int, radius: float) -> np.ndarray:
    """``n`` points spread evenly over a disk (Vogel's spiral), ``(n, 2)``."""
    j = np.arange(n) + 0.5
    r = radius * np.sqrt(j / n)
    a = j * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)
