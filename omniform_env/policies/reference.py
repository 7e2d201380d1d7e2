"""The reference policy: the paper's feedback-linearising visual-servoing law, eq. (13)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..checks import check_real
from ..env.batch import ACTION_BOUND
from ..env.layouts import SUMMARY_FIELDS, SUMMARY_SIZE
from ..env.modes import OBSERVATION_MODES
from ..geometry.camera import interaction_matrices
from ..numerics import solve_2x2
from .features import FeaturesAdapter

__all__ = ["FeedbackLinearizationPolicy", "feedback_linearization"]


def feedback_linearization(pixel, desired, leader_term, k1: float, k2: float, z_ground: float,
                           det_eps: float = 1e-6) -> np.ndarray:
    """Eq. (13): u_f = -H(p)^-1 (G d + K (p - p_d)), batched over ``(...)``.

    ``pixel``, ``desired``, ``leader_term``: ``(..., 2)``. Returns (v_f, omega_f)
    ``(..., 2)``. Near the singular sets of H (x = 0 and the horizon, where
    det H -> 0, ``docs/paper.md``) the determinant is held at ``det_eps`` in magnitude so
    the result stays finite; callers saturate it to the actuator limits.
    """
    p = np.asarray(pixel, dtype=np.float64)
    H, _ = interaction_matrices(p, z_ground)
    rhs = np.asarray(leader_term) + np.array([k1, k2]) * (p - np.asarray(desired))
    # -H^-1 rhs through the adjugate, the determinant held at det_eps: large but finite near singular H
    x, _ = solve_2x2(H, rhs, det_floor=det_eps)
    return -x


class FeedbackLinearizationPolicy:
    """Eq. (13) on the observation alone: G d from eq. (15) with the observed flows.

    Works on the summary observation layout (``obs_mode`` ``"oracle"`` or
    ``"segmented"``), and on ``"features"`` observations when built for them
    (``env.obs_mode == "features"`` or ``obs_mode="features"``): then a
    :class:`~omniform_env.policies.features.FeaturesAdapter` runs the same
    perception pipeline as ``"segmented"`` on the raw tracked points, one tracker
    per follower, started by the cue in the observation after reset. Then
    G d = (observed flow) - H(p) (own-motion estimate), and
    u_f = -H^-1 (G d + K e), scaled to the normalised action and saturated to
    [-1, 1] when the scenario has actuator limits (to +-``unbounded_limit``
    otherwise, so that nothing is ever infinite). When the observation says the
    followed robot is not measured (valid = 0) it repeats the last command.

    Args:
        env: a :class:`~omniform_env.env.parallel.FormationEnv` (or anything with
            ``scenario``) to take gains, Z_ground, action scale and limits from.
        k1, k2, z_ground, action_scale, saturate: override those values.
        unbounded_limit: bound on |action| when ``saturate`` is False (default: the
            batch's own :data:`~omniform_env.env.batch.ACTION_BOUND`).
        obs_mode: the observations it will get (default: ``env.obs_mode``).

    Call it on the dict of observations from ``env.reset``/``env.step`` to get
    the dict of actions, or use :meth:`act` on a ``(..., D)`` array.
    """

    def __init__(self, env: Any = None, *, k1: float | None = None, k2: float | None = None,
                 z_ground: float | None = None, action_scale=None, saturate: bool | None = None,
                 unbounded_limit: float = ACTION_BOUND, det_eps: float = 1e-6, obs_mode: str | None = None):
        sc = getattr(env, "scenario", None)
        if obs_mode == "features" and sc is None:
            raise ValueError("FeedbackLinearizationPolicy on features observations needs env= (its sensor settings)")
        if sc is None and None in (k1, k2, z_ground, action_scale, saturate):
            raise ValueError("FeedbackLinearizationPolicy needs env= or all of "
                             "k1, k2, z_ground, action_scale, saturate")
        self.k1 = check_real(sc.k1 if k1 is None else k1, "k1 (gain)", low=0.0, low_open=True)
        self.k2 = check_real(sc.k2 if k2 is None else k2, "k2 (gain)", low=0.0, low_open=True)
        self.z_ground = check_real(sc.z_ground if z_ground is None else z_ground, "z_ground", high=0.0,
                                   high_open=True)
        scale = (sc.v_max, sc.omega_max) if action_scale is None else action_scale
        arr = np.asarray(scale) if not isinstance(scale, str) else np.asarray([])
        if arr.shape != (2,) or arr.dtype.kind not in "iuf" or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ValueError(f"action_scale must be two positive numbers, got {scale!r}")
        self.action_scale = arr.astype(np.float64)
        self.saturate = bool(sc.actuator_limits if saturate is None else saturate)
        self.limit = 1.0 if self.saturate else check_real(unbounded_limit, "unbounded_limit", low=0.0, low_open=True)
        self.det_eps = check_real(det_eps, "det_eps", low=0.0, low_open=True)
        mode = getattr(env, "obs_mode", None) if obs_mode is None else obs_mode
        model = OBSERVATION_MODES.get(mode) if isinstance(mode, str) else None
        if model is not None and mode != "features" and not model.summary_layout:
            readable = [m for m, c in OBSERVATION_MODES.items() if c.summary_layout or m == "features"]
            raise ValueError(f"FeedbackLinearizationPolicy reads the summary layout or features observations "
                             f"(obs_mode {', '.join(readable)}), not obs_mode {mode!r}: its observations "
                             f"carry no estimate of the followed robot")
        # the features path, explicit: only a policy built for features observations runs a pipeline
        self.features = FeaturesAdapter(sc) if mode == "features" else None
        self.obs_mode = mode

    def reset(self) -> None:
        """Forget the trackers of the features path (the next observation carries the cue)."""
        if self.features is not None:
            self.features.reset()

    def act(self, obs) -> np.ndarray:
        """Normalised actions ``(..., 2)`` float32 from summary ``(..., 15)`` or features observations.

        On a features policy the observations go through its :class:`FeaturesAdapter`
        first (its trackers keep state between calls: one row per follower, in order).
        """
        o = np.asarray(obs, dtype=np.float64)
        if self.features is not None:
            lead = o.shape[:-1]
            o = self.features(o.reshape(-1, o.shape[-1])).astype(np.float64).reshape(lead + (-1,))
        if o.shape[-1] != SUMMARY_SIZE:
            raise ValueError(f"FeedbackLinearizationPolicy needs the summary observation layout "
                             f"(size {SUMMARY_SIZE}), got size {o.shape[-1]}; for features "
                             f"observations build it with obs_mode='features' (or from a features env)")
        o = np.nan_to_num(o, nan=0.0, posinf=0.0, neginf=0.0)
        p = o[..., SUMMARY_FIELDS["pixel"]]
        H, _ = interaction_matrices(p, self.z_ground)
        own = o[..., SUMMARY_FIELDS["own_motion"]]
        # eq. (15): G d = (flow of the followed robot) - H(p) u_f, u_f from eq. (14)
        leader_term = o[..., SUMMARY_FIELDS["flow"]] - (H @ own[..., None])[..., 0]
        u = feedback_linearization(p, o[..., SUMMARY_FIELDS["desired"]], leader_term, self.k1, self.k2,
                                   self.z_ground, self.det_eps)
        valid = o[..., SUMMARY_FIELDS["valid"]] > 0.5
        u = np.where(valid, u, o[..., SUMMARY_FIELDS["last_command"]])
        return np.clip(u / self.action_scale, -self.limit, self.limit).astype(np.float32)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not observations:
            return {}
        agents = list(observations)
        obs = np.stack([observations[a] for a in agents])
        if self.features is not None:
            # one tracker row per follower for the whole episode, even as followers finish
            full, rows = self.features.rows(agents, obs)
            return {a: actions for a, actions in zip(agents, self.act(full)[rows])}
        actions = self.act(obs)
        return {a: actions[i] for i, a in enumerate(agents)}
