"""One row per follower, fixed for the episode: what a policy with state does with a dict of observations."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["fixed_rows", "row_indices"]


def fixed_rows(agents: Sequence[str], observations: Mapping[str, np.ndarray],
               who: str) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """The live followers' observations in their rows: ``(full (R, D) float64, present (R,) bool, index)``.

    Follower ``agents[i]`` is row i whether or not it is still running, so a policy that keeps
    state per row (a filter, an LSTM) keeps each follower's for the whole episode; the rows of
    followers that have finished are zero, and ``present`` says which rows have an observation.
    ``observations`` must not be empty; a name not in ``agents`` is a ``ValueError`` naming
    ``who`` and it.

    >>> full, present, index = fixed_rows(["a", "b"], {"b": np.ones(2)}, "policy")
    >>> full.tolist(), present.tolist(), index
    ([[0.0, 0.0], [1.0, 1.0]], [False, True], {'a': 0, 'b': 1})
    """
    index = {a: i for i, a in enumerate(agents)}
    unknown = [a for a in observations if a not in index]
    if unknown:
        raise ValueError(f"{who} keeps one row per follower of {list(agents)}, got observations of "
                         f"unknown agents {unknown}")
    full = np.zeros((len(index), np.shape(next(iter(observations.values())))[-1]))
    present = np.zeros(len(index), dtype=bool)
    for a, o in observations.items():
        full[index[a]], present[index[a]] = o, True
    return full, present, index


def row_indices(rows, n: int) -> np.ndarray:
    """``rows`` (None: all ``n``, a boolean mask or indices) as sorted distinct indices into ``n`` rows.

    >>> row_indices(np.array([True, False, True]), 3).tolist(), row_indices([2, 0, 2], 3).tolist()
    ([0, 2], [0, 2])
    """
    if rows is None:
        return np.arange(n)
    r = np.asarray(rows)
    return np.flatnonzero(r) if r.dtype == bool else np.unique(r.astype(np.int64))
