"""Counter-based pseudo-random numbers: a value is a pure function of integer keys.

A measurement's noise is hashed from (world key, camera, feature, step), so a
feature seen in several track windows carries the same measurement in each, as
with a real tracker, with no generator state to carry between steps.

Every random quantity draws from its own *stream*: a named range of 64-bit
words, word j of a hash h being splitmix64's j-th output from the seed h,
``mix(h + j * golden)``. :class:`Streams` hands out the ranges one after
another, so two quantities never share a word, by construction;
:data:`SENSOR_STREAMS` is the vision layer's table of them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mix", "hash_keys", "draw_keys", "Streams", "SENSOR_STREAMS", "uniform", "uniform_pair", "normal_pair"]

_GOLDEN = 0x9E3779B97F4A7C15
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S32, _S11 = (np.uint64(s) for s in (30, 27, 31, 32, 11))
_LOW32 = np.uint64(0xFFFFFFFF)


def mix(x: np.ndarray) -> np.ndarray:
    """splitmix64 of ``x``: its finaliser applied to ``x + golden``, on uint64 arrays (wrapping arithmetic).

    >>> int(mix(np.uint64(0)))        # splitmix64's first output from seed 0
    16294208416658607535
    """
    z = np.asarray(x, dtype=np.uint64) + np.uint64(_GOLDEN)
    z ^= z >> _S30                        # in place: one temporary per line instead of three
    z *= _M1
    z ^= z >> _S27
    z *= _M2
    z ^= z >> _S31
    return z


def hash_keys(*keys) -> np.ndarray:
    """Hash of broadcast integer key arrays (a loop over the few keys, not over points)."""
    h = np.uint64(0)
    for k in keys:
        h = mix(np.asarray(h, dtype=np.uint64) ^ np.asarray(k).astype(np.uint64))
    return h


def draw_keys(rng, idx: np.ndarray) -> np.ndarray:
    """One uint64 key per world of ``idx``: from one generator for all, or world i's from ``rng[i]`` (a sequence).

    With one generator per world, a world's key does not depend on the batch it is in.
    """
    if isinstance(rng, np.random.Generator):
        return rng.integers(0, 2 ** 63, size=len(idx), dtype=np.uint64)
    return np.array([rng[i].integers(0, 2 ** 63, size=1, dtype=np.uint64)[0] for i in idx], dtype=np.uint64)


class Streams:
    """Named streams of random words: each name owns ``count`` words that no other name uses.

    ``Streams(dropout=1, pixel_noise=1)`` gives ``dropout`` word 1 and
    ``pixel_noise`` word 2 of every hash. :meth:`word` returns word ``index`` of
    a stream for an array of hashes.

    >>> s = Streams(a=1, b=2)
    >>> s.words("a"), s.words("b")
    (range(1, 2), range(2, 4))
    """

    def __init__(self, **counts: int):
        self._range: dict[str, range] = {}
        first = 1
        for name, count in counts.items():
            if isinstance(count, bool) or not isinstance(count, int) or count < 1:
                raise ValueError(f"stream {name!r} needs a positive whole number of words, got {count!r}")
            self._range[name] = range(first, first + count)
            first += count

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._range)

    def words(self, name: str) -> range:
        """The word numbers that stream ``name`` owns."""
        if name not in self._range:
            raise KeyError(f"unknown random stream {name!r} (streams: {', '.join(self._range)})")
        return self._range[name]

    def offset(self, name: str, index: int = 0) -> np.uint64:
        """What word ``index`` of stream ``name`` adds to a hash before :func:`mix` (uint64)."""
        words = self.words(name)
        if not 0 <= index < len(words):
            raise IndexError(f"stream {name!r} has {len(words)} word(s), asked for word {index}")
        return np.uint64((words[index] * _GOLDEN) % 2 ** 64)

    def word(self, h: np.ndarray, name: str, index: int = 0) -> np.ndarray:
        """Word ``index`` of stream ``name`` for hashes ``h`` (uint64, any shape): ``mix(h + offset)``."""
        return mix(np.asarray(h, dtype=np.uint64) + self.offset(name, index))


SENSOR_STREAMS = Streams(
    floor_jitter=1,      # a floor feature's position inside its cell (x, y): scene.py
    priority=1,          # a feature's rank for the K budget
    order=1,             # a tracked point's place in the output, per step (sensor.row_order: shuffled)
    dropout=1,           # a measurement is lost
    outlier=1,           # a measurement is a mismatch
    pixel_noise=1,       # a measurement's (x, y) pixel noise
    outlier_error=1,     # a mismatch's (x, y) position error
    flow_noise=1,        # extra (x, y) noise on a flow
    row=1,               # a free row's draw for the new tracks, per step (sensor.row_order: tracks)
)
"""Every random quantity of the simulated camera, one stream each."""


def uniform(word: np.ndarray) -> np.ndarray:
    """U[0, 1) from the top 53 bits of a word (float64)."""
    return (word >> _S11).astype(np.float64) * 2.0 ** -53


def uniform_pair(word: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two independent U[0, 1) from the two 32-bit halves of a word (float64, steps of 2^-32)."""
    return (word >> _S32).astype(np.float64) * 2.0 ** -32, (word & _LOW32).astype(np.float64) * 2.0 ** -32


def normal_pair(word: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two independent N(0, 1) from one word: Box-Muller on its two 32-bit halves (float64).

    The angle's cosine and sine are taken in float32 (numpy's float64 ones are
    25x slower here): that changes a draw by < 4e-6 of a standard deviation.
    """
    radius = np.sqrt(-2.0 * np.log(1.0 - (word >> _S32).astype(np.float64) * 2.0 ** -32))  # 1 - u in (0, 1]
    angle = (word & _LOW32).astype(np.float32) * np.float32(2.0 * np.pi * 2.0 ** -32)
    return radius * np.cos(angle), radius * np.sin(angle)
