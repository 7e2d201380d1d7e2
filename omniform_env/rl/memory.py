"""Memory in front of a feed-forward policy: frame stacking, or the Kalman filter of the filtered reference.

A policy without memory sees one step's estimates, whose error is correlated from step to
step; these give it the past, per follower, reset with the follower's episode:

* ``frame_stack`` (``frames: k``): the last k observations side by side, oldest first
  (``(k D,)``); at an episode's start the first observation fills every frame, as
  Gymnasium's ``FrameStackObservation(padding_type="reset")`` does.
* ``filter``: the summary observation with the followed pixel, the image error, G d and
  the flow replaced by the Kalman estimates of
  :class:`~omniform_env.policies.filtered.FilteredReferencePolicy` (its
  :meth:`~omniform_env.policies.filtered.FilteredReferencePolicy.filtered_observations`),
  same layout and size. Summary layouts only (``oracle``, ``segmented``, ``image_segmented``).
* ``estimator`` (``path: FOLDER``): the learned estimator of :mod:`omniform_env.rl.estimator` on
  ``features`` observations: per-track memberships with memory, giving the summary layout (15
  numbers) from the tracked points alone, with no perception pipeline.

The same memory runs wherever the policy does: inside :class:`~omniform_env.rl.vec_env.SB3VecEnv`
in training (one row per slot, reset when the slot's world restarts) and in
:class:`~omniform_env.rl.checkpoints.SB3Policy` in evaluation (one row per follower of
``env.possible_agents``, reset by :meth:`SB3Policy.reset <omniform_env.rl.checkpoints.SB3Policy.reset>`
at each episode's start), built from the checkpoint's ``memory`` block, so a checkpoint is
always evaluated behind the memory it was trained with.

A recurrent policy (``algorithm: recurrent_ppo``) is the other kind of memory: the network's
own LSTM state, kept per row the same way (see :class:`~omniform_env.rl.checkpoints.SB3Policy`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from ..checks import shown
from ..policies.rows import row_indices

__all__ = ["MEMORY_KINDS", "MEMORY_DEFAULTS", "FrameStack", "FilterMemory", "EstimatorMemory", "check_memory_config",
           "make_memory", "memory_space"]

MEMORY_KINDS = ("none", "frame_stack", "filter", "estimator")
MEMORY_DEFAULTS: dict[str, Any] = {"kind": "none", "frames": 4}
_ESTIMATOR_KEYS = ("path",)               # kind estimator only: the folder of its trained weights
_MAX_FRAMES = 64


def check_memory_config(block, error=ValueError) -> dict:
    """The resolved ``memory`` block (defaults filled), or ``error`` naming ``memory.<key>``."""
    if block is None:
        return dict(MEMORY_DEFAULTS)
    if not isinstance(block, dict):
        raise error(f"memory must be a mapping (kind: {' | '.join(MEMORY_KINDS)}), got {shown(block)}")
    unknown = sorted(set(block) - set(MEMORY_DEFAULTS) - set(_ESTIMATOR_KEYS))
    if unknown:
        raise error(f"unknown key memory.{unknown[0]} (allowed: {', '.join([*MEMORY_DEFAULTS, *_ESTIMATOR_KEYS])})")
    out = dict(MEMORY_DEFAULTS, **block)
    if out["kind"] not in MEMORY_KINDS:
        raise error(f"memory.kind must be one of {', '.join(MEMORY_KINDS)}, got {shown(out['kind'])}")
    if out["kind"] == "estimator":
        if not isinstance(out.get("path"), str) or not out["path"]:
            raise error(f"memory.path must name the estimator's folder (kind estimator), got {shown(out.get('path'))}")
    elif "path" in out:
        raise error(f"memory.path is for memory.kind estimator only, got kind {shown(out['kind'])}")
    k = out["frames"]
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= _MAX_FRAMES:
        raise error(f"memory.frames must be an integer in [1, {_MAX_FRAMES}], got {shown(k)}")
    return out


class FrameStack:
    """The last ``frames`` vector observations of each row side by side, oldest first.

    Args:
        space: the per-row observation space (a 1-D ``Box``).
        frames: how many observations (k); the output space is ``Box`` of ``(k D,)``.

    :meth:`step` takes ``obs (B, D)`` (B rows, fixed from the first call after a full
    :meth:`reset`) and returns ``(B, k D)`` float32; ``rows`` limits which rows take the new
    observation (the others keep theirs). A row just reset fills all k frames with its first
    observation.
    """

    def __init__(self, space: spaces.Space, frames: int):
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"memory kind frame_stack stacks vector observations, got the space {space}")
        self.frames = int(frames)
        self.size = int(space.shape[0])
        self.observation_space = spaces.Box(np.tile(space.low, self.frames), np.tile(space.high, self.frames),
                                            dtype=space.dtype)
        self.reset()

    def reset(self, rows=None) -> None:
        """Forget every row (``rows=None``: the row count is set again by the next step) or the given rows."""
        if rows is None:
            self._frames = np.zeros((0, self.frames, self.size), np.float32)
            self._fresh = np.zeros(0, dtype=bool)
        elif len(self._fresh):                     # else nothing is held yet
            self._fresh[row_indices(rows, len(self._fresh))] = True

    def step(self, obs, rows=None) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != self.size:
            raise ValueError(f"frame_stack memory takes observations (B, {self.size}), got shape {o.shape}")
        if len(self._fresh) == 0:
            self._frames = np.zeros((len(o), self.frames, self.size), np.float32)
            self._fresh = np.ones(len(o), dtype=bool)
        elif len(o) != len(self._fresh):
            raise ValueError(f"frame_stack memory holds {len(self._fresh)} rows since its last reset, got {len(o)}")
        sel = row_indices(rows, len(o))
        fresh = self._fresh[sel]
        buf = self._frames
        buf[sel, :-1] = buf[sel, 1:]
        buf[sel, -1] = o[sel]
        started = sel[fresh]
        buf[started] = o[started, None, :]
        self._fresh[sel] = False
        return buf.reshape(len(o), -1).copy()


class FilterMemory:
    """The Kalman estimates of :class:`~omniform_env.policies.filtered.FilteredReferencePolicy` in the summary layout.

    Args:
        env: what the filter reads its step, camera and gains from (a ``FormationEnv`` or
            ``FormationBatch``).
        space: the per-row observation space (the summary layout's ``Box``); unchanged.

    :meth:`step` and :meth:`reset` as :class:`FrameStack`'s; rows not stepped keep their state
    and their last output.

    A residual policy behind this memory (``residual_scale``) takes its base action from eq. (13)
    on this output (``reference_reads``): with a zero correction it is the filtered reference.
    """

    reference_reads = True

    def __init__(self, env, space: spaces.Space, obs_mode: str | None = None):
        from ..env.layouts import SUMMARY_SIZE
        from ..policies.filtered import FilteredReferencePolicy

        mode = obs_mode or getattr(env, "obs_mode", None)
        if not isinstance(space, spaces.Box) or space.shape != (SUMMARY_SIZE,):
            raise ValueError(f"memory kind filter reads the summary layout ({SUMMARY_SIZE} numbers: obs_mode oracle, "
                             f"segmented, image_segmented), got obs_mode {mode!r} with the space {space}")
        self.observation_space = space
        self.filter = FilteredReferencePolicy(env, obs_mode=mode)
        self._last = np.zeros((0, SUMMARY_SIZE), np.float32)

    def reset(self, rows=None) -> None:
        held = len(self._last)                   # the rows the filter holds since its last full reset
        if rows is None or held == 0:
            self.filter.reset()
            self._last = np.zeros((0, self._last.shape[1]), np.float32)
        else:
            self.filter.reset(row_indices(rows, held))

    def step(self, obs, rows=None) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32)
        if rows is None or len(self._last) != len(o):           # every row steps (the first call: all start)
            self._last = self.filter.filtered_observations(o)
            return self._last.copy()
        stepping = np.zeros(len(o), dtype=bool)
        stepping[row_indices(rows, len(o))] = True
        out = self.filter.filtered_observations(o, stepping)
        out[~stepping] = self._last[~stepping]                    # the others keep their last output
        self._last = out
        return out.copy()


class EstimatorMemory:
    """The learned estimator of :mod:`omniform_env.rl.estimator` on ``features`` observations: the summary layout.

    Args:
        path: the estimator's folder (``estimator.pt``, ``estimator.json``).
        env: the environment (its ``scenario.dt`` must be the estimator's).
        space: the per-row ``features`` observation space.

    :meth:`step` and :meth:`reset` as :class:`FrameStack`'s; the output is ``Box (15,)``, the
    summary layout. A residual policy behind it takes eq. (13) on this output (``reference_reads``).
    """

    reference_reads = True

    def __init__(self, path: str, env, space: spaces.Space):
        from ..env.layouts import HEADER_SIZE, SUMMARY_SIZE
        from .estimator import load_estimator

        if not isinstance(space, spaces.Box) or len(space.shape) != 1 or space.shape[0] <= HEADER_SIZE + SUMMARY_SIZE:
            raise ValueError(f"memory kind estimator reads features observations (obs_mode features), got the "
                             f"space {space}")
        self.estimator = load_estimator(path)
        dt = float(getattr(getattr(env, "scenario", None), "dt", self.estimator.dt))
        if abs(dt - self.estimator.dt) > 1e-12:
            raise ValueError(f"memory.path {path!r}: the estimator predicts over dt = {self.estimator.dt}, "
                             f"the environment steps dt = {dt}")
        self.observation_space = _summary_box()

    def reset(self, rows=None) -> None:
        self.estimator.reset(rows)

    def step(self, obs, rows=None) -> np.ndarray:
        return self.estimator.step(obs, rows)


def _summary_box() -> spaces.Box:
    from ..env.layouts import SUMMARY_SIZE

    return spaces.Box(-np.inf, np.inf, (SUMMARY_SIZE,), np.float32)


def make_memory(block, env, space: spaces.Space, obs_mode: str | None = None):
    """The memory of a ``memory`` config block for observations of ``space`` (None for kind ``none``)."""
    cfg = check_memory_config(block)
    if cfg["kind"] == "frame_stack":
        return FrameStack(space, cfg["frames"])
    if cfg["kind"] == "filter":
        return FilterMemory(env, space, obs_mode)
    if cfg["kind"] == "estimator":
        return EstimatorMemory(cfg["path"], env, space)
    return None


def memory_space(block, space: spaces.Space) -> spaces.Space:
    """What a policy behind the memory of ``block`` sees, for environment observations of ``space``."""
    cfg = check_memory_config(block)
    if cfg["kind"] == "frame_stack":
        return FrameStack(space, cfg["frames"]).observation_space
    if cfg["kind"] == "estimator":
        return _summary_box()
    return space
