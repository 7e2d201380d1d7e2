"""Counter-based pseudo-random numbers: a value is a pure function of integer keys.

A measurement's noise is hashed from (world key, camera, feature, step), so a
feature seen in several track windows carries the same measurement in each, as
with a real tracker, with no generator state to carry between steps.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mix", "hash_keys", "uniform", "normal"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def mix(x: np.ndarray) -> np.ndarray:
    """splitmix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = x + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def hash_keys(*keys) -> np.ndarray:
    """Hash of broadcast integer key arrays (a loop over the few keys, not over points)."""
    h = np.uint64(0)
    for k in keys:
        h = mix(np.asarray(h, dtype=np.uint64) ^ np.asarray(k).astype(np.uint64))
    return h


def uniform(h: np.ndarray, channel: int) -> np.ndarray:
    """U[0, 1) from a hash and a channel number."""
    return (mix(h ^ np.uint64(channel * 0x1000193 + 7)) >> np.uint64(11)).astype(np.float64) * 2.0 ** -53


def normal(h: np.ndarray, channel: int) -> np.ndarray:
    """N(0, 1) by Box-Muller from two uniforms of ``h``."""
    u1 = 1.0 - uniform(h, 2 * channel)          # (0, 1]: log is finite
    u2 = uniform(h, 2 * channel + 1)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
