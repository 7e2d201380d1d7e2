"""Checks of values that come from users: each returns the value checked or raises ``ValueError`` naming it.

The bottom layer beside :mod:`.numerics`: every front end (the batch, the PettingZoo and
Gymnasium views, the vectorised adapters, the scripts) checks its arguments here, so a
bad seed, count, mask or action gets the same clear message wherever it enters.
"""

from __future__ import annotations

import math
import numbers
import reprlib
import warnings
from collections.abc import Mapping

import numpy as np

__all__ = ["shown", "check_integer", "check_seed", "check_reset_options", "check_real", "check_mask",
           "check_real_array"]

_REPR = reprlib.Repr()
_REPR.maxstring, _REPR.maxother, _REPR.maxlist = 60, 60, 8


def shown(value) -> str:
    """A short ``repr`` of ``value`` for an error message (long strings, lists and arrays cut)."""
    if isinstance(value, np.ndarray):
        return np.array2string(value, threshold=8, edgeitems=2, max_line_width=80)
    return _REPR.repr(value)


def _is_integer(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def check_integer(value, name: str, *, low: int | None = None, high: int | None = None) -> int:
    """``value`` as ``int``: a Python or NumPy integer (not a bool, not a float), in ``[low, high]``.

    >>> check_integer(3, "num_worlds", low=1)
    3
    >>> check_integer(2.7, "num_worlds", low=1)
    Traceback (most recent call last):
    ...
    ValueError: num_worlds must be an integer >= 1, got 2.7
    """
    if low is not None and high is not None:
        want = f"an integer in [{low}, {high}]"
    else:
        want = "an integer" + (f" >= {low}" if low is not None else "") + (f" <= {high}" if high is not None else "")
    if not _is_integer(value) or (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f"{name} must be {want}, got {shown(value)}")
    return int(value)


def check_reset_options(options) -> None:
    """``reset(options=...)``: the environments take no reset options.

    None or a mapping, as the PettingZoo and Gymnasium APIs type it; anything else is a
    ``ValueError``. A non-empty mapping is accepted (the ecosystems' API tests pass one) but has
    no effect, and a ``UserWarning`` names its keys: a scenario's settings are arguments of
    ``make(name, **overrides)`` or of the constructor, not of reset.

    >>> check_reset_options(None), check_reset_options({})
    (None, None)
    """
    if options is None or (isinstance(options, Mapping) and not options):
        return
    if not isinstance(options, Mapping):
        raise ValueError(f"reset() options must be None or a mapping, got {shown(options)}; the environments "
                         f"take no reset options (scenario settings are arguments of make(...))")
    warnings.warn(f"reset() options have no effect here, got keys {sorted(map(str, options))}: scenario settings "
                  f"are arguments of make(...) / the environment's constructor", UserWarning, stacklevel=3)


def check_seed(seed, name: str = "seed") -> int | None:
    """A seed: None (fresh entropy) or an integer >= 0.

    >>> check_seed(None), check_seed(7)
    (None, 7)
    """
    return None if seed is None else check_integer(seed, name, low=0)


def check_real(value, name: str, *, low: float | None = None, high: float | None = None,
               low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a finite ``float`` (a real number, not a bool or a string) in the given bounds.

    >>> check_real(0.5, "transient", low=0.0)
    0.5
    >>> check_real(float("nan"), "transient", low=0.0)
    Traceback (most recent call last):
    ...
    ValueError: transient must be a finite number >= 0.0, got nan
    """
    want = "a finite number"
    if low is not None:
        want += f" {'>' if low_open else '>='} {low}"
    if high is not None:
        want += f"{',' if low is not None else ''} {'<' if high_open else '<='} {high}"
    ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        raise ValueError(f"{name} must be {want}, got {shown(value)}")
    return float(value)


def check_mask(mask, size: int, name: str = "mask") -> np.ndarray:
    """A boolean mask of shape ``(size,)`` (a copy); integers are refused, not read as booleans.

    >>> check_mask([True, False], 2).tolist()
    [True, False]
    """
    arr = np.asarray(mask)
    if arr.dtype != np.bool_:
        raise ValueError(f"{name} must be a boolean array of shape ({size},), got dtype {arr.dtype}: {shown(mask)} "
                         f"(for world indices i use a mask with mask[i] = True)")
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},) (one entry per world), got shape {arr.shape}")
    return arr.copy()


def check_real_array(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``value`` as a float64 array of exactly ``shape``: real numbers only (no strings, None, complex, bools).

    Non-finite entries are allowed here; the caller decides what they mean.

    >>> check_real_array([[0.5, 1]], (1, 2), "actions").dtype
    dtype('float64')
    >>> check_real_array("ab", (2,), "action")
    Traceback (most recent call last):
    ...
    ValueError: action must be real numbers of shape (2,), got 'ab' (dtype <U2)
    """
    arr = value if isinstance(value, np.ndarray) else None
    if arr is None:
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError):  # ragged nested sequences
            raise ValueError(f"{name} must be real numbers of shape {shape}, got {shown(value)}") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be real numbers of shape {shape}, got {shown(value)} (dtype {arr.dtype})")
    if arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got shape {arr.shape}")
    return arr.astype(np.float64, copy=False)
