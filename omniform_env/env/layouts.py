"""Observation layouts: the one declaration of what each index of an observation vector means.

Each layout is a tuple of ``(name, size, quantity, units)`` rows; the slices
(:data:`SUMMARY_FIELDS`, :data:`HEADER_FIELDS`) and the documentation tables
(:func:`layout_table`, used by the docstrings of the environment and the
modes) are derived from it, so they cannot disagree.

* **summary** (``oracle`` and ``segmented``): the followed robot's image
  quantities, the inputs of eq. (13);
* **features header** (``features``): the first entries of a features
  observation, before the K tracked points (layout of
  :class:`~omniform_env.vision.sensor.FeatureSensor`).
"""

from __future__ import annotations

import numpy as np

from ..vision.config import SensorConfig, point_size

__all__ = [
    "SUMMARY_LAYOUT",
    "SUMMARY_FIELDS",
    "SUMMARY_SIZE",
    "HEADER_LAYOUT",
    "HEADER_FIELDS",
    "HEADER_SIZE",
    "POINT_LAYOUT",
    "features_size",
    "layout_indices",
    "layout_table",
    "summary_vector",
]

SUMMARY_LAYOUT = (
    ("pixel", 2, "(x, y) image position of the followed robot, eq. (1)", "image"),
    ("flow", 2, "its optical flow (x', y'), eq. (12)", "image / s"),
    ("own_motion", 2, "own-motion estimate (v_f, omega_f), eq. (14)", "m/s, rad/s"),
    ("desired", 2, "desired image position (x_d, y_d)", "image"),
    ("error", 2, "image error (x - x_d, y - y_d)", "image"),
    ("leader_term", 2, "G d, the followed robot's term of eq. (12), eq. (15)", "image / s"),
    ("valid", 1, "1 when the followed robot is measured, else 0", "-"),
    ("last_command", 2, "last command sent (v_f, omega_f)", "m/s, rad/s"),
)

HEADER_LAYOUT = (
    ("desired", 2, "desired image position (x_d, y_d)", "image"),
    ("last_command", 2, "last command sent (v_f, omega_f)", "m/s, rad/s"),
    ("cue", 2, "association cue: the followed robot's pixel (at reset only)", "image"),
    ("cue_valid", 1, "1 on the observation right after reset, else 0", "-"),
    ("frames", 1, "valid flow frames in the window (0 ... m)", "-"),
)

POINT_LAYOUT = (
    ("pixel", 2, "current pixel (x, y) of a tracked point", "image"),
    ("flows", "2m", "its m flows (x', y'), oldest first, 0 where not yet measured", "image / s"),
    ("valid", 1, "1 for a tracked point, 0 for padding (then all zeros)", "-"),
)


def _slices(layout) -> dict[str, slice]:
    out, start = {}, 0
    for name, size, _, _ in layout:
        out[name] = slice(start, start + size)
        start += size
    return out


SUMMARY_FIELDS = _slices(SUMMARY_LAYOUT)
SUMMARY_SIZE = SUMMARY_FIELDS["last_command"].stop
HEADER_FIELDS = _slices(HEADER_LAYOUT)
HEADER_SIZE = HEADER_FIELDS["frames"].stop


def features_size(config: SensorConfig) -> int:
    """D of the features observation: the header, then K = ``max_features`` points of :func:`point_size` numbers."""
    return HEADER_SIZE + config.max_features * point_size(config)


def layout_indices(layout, offset: int = 0) -> list[str]:
    """The index label of each entry of ``layout``; after an entry of symbolic size the labels carry it.

    >>> layout_indices(POINT_LAYOUT)
    ['0, 1', '2 ... 1 + 2m', '2 + 2m']
    """
    labels, start, symbolic = [], offset, ""
    for _name, size, _quantity, _units in layout:
        if isinstance(size, int):
            ks = [f"{k}{symbolic}" for k in range(start, start + size)]
            labels.append(", ".join(ks) if size <= 2 else f"{ks[0]} ... {ks[-1]}")
            start += size
        else:  # a size in m: the entries after it are offset by it
            labels.append(f"{start}{symbolic} ... {start - 1}{symbolic} + {size}")
            symbolic += f" + {size}"
    return labels


def layout_table(layout, offset: int = 0, indent: str = "    ") -> str:
    """An RST table of ``layout`` by index (:func:`layout_indices`)."""
    rows = [(idx, quantity, units) for idx, (_name, _size, quantity, units)
            in zip(layout_indices(layout, offset), layout)]
    w0 = max(5, *(len(r[0]) for r in rows))
    w1 = max(len(r[1]) for r in rows)
    w2 = max(5, *(len(r[2]) for r in rows))
    rule = f"{'=' * w0}  {'=' * w1}  {'=' * w2}"
    lines = [rule, f"{'index':<{w0}}  {'quantity':<{w1}}  {'units':<{w2}}", rule]
    lines += [f"{a:<{w0}}  {b:<{w1}}  {c:<{w2}}".rstrip() for a, b, c in rows]
    lines.append(rule)
    return "\n".join(indent + line for line in lines)


def summary_vector(pixel, flow, own_motion, desired, leader_term, valid, last_command) -> np.ndarray:
    """Assemble the summary layout ``(..., 15)`` float32 from its parts (each ``(..., k)``; ``valid (...)``).

    Each part is written into its slice of one preallocated array (no concatenation).
    """
    pixel = np.asarray(pixel)
    out = np.empty(pixel.shape[:-1] + (SUMMARY_SIZE,), dtype=np.float32)
    f = SUMMARY_FIELDS
    out[..., f["pixel"]] = pixel
    out[..., f["flow"]] = flow
    out[..., f["own_motion"]] = own_motion
    out[..., f["desired"]] = desired
    np.subtract(pixel, desired, out=out[..., f["error"]], casting="unsafe")
    out[..., f["leader_term"]] = leader_term
    out[..., f["valid"].start] = valid
    out[..., f["last_command"]] = last_command
    return out
