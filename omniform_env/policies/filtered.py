"""The filtered reference: eq. (13) on a Kalman estimate of the followed pixel and of G d.

The estimated pixel of the followed robot carries noise that is correlated from step to step,
and eq. (13) passes it straight into the command. Eq. (12) says how that pixel moves,
p' = H(p) u_f + G(p) d, and the follower knows u_f (the command it sent), so a filter can
predict the pixel and weigh each new measurement against the prediction:

* state, per follower: the pixel p and the leader term g = G(p) d (a random walk);
* prediction over one step dt: p <- p + dt (H(p) u_f + g), g <- g;
* measurements: the observation's pixel, and g from eq. (15) on the observed flow and the
  own-motion estimate (the reference policy's G d);
* the command: eq. (13) on the filtered p and g (:func:`~omniform_env.policies.reference.feedback_linearization`).

While the followed robot is not measured (valid = 0) the filter only predicts, and the command
follows the prediction. The filter has memory, so :meth:`FilteredReferencePolicy.reset` must be
called at each episode's start (the evaluation harness does; ``reset(rows)`` forgets some rows).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..checks import check_real
from ..env.layouts import SUMMARY_FIELDS, SUMMARY_SIZE
from ..geometry.camera import image_velocity_terms, interaction_matrices
from .reference import FeedbackLinearizationPolicy, feedback_linearization
from .rows import fixed_rows

__all__ = ["FilteredReferencePolicy", "FILTER_DEFAULTS", "PREDICTIONS"]

PREDICTIONS = ("flow", "command")
"""How the filter predicts the pixel over a step: by the followed robot's measured flow (its tracked
points' motion, which does not jump when the group's members change), or by eq. (12) with the sent
command and the filtered G d."""

FILTER_DEFAULTS = {
    "pixel_noise": 4e-2,         # [image units] std of the pixel measurement (its error is coloured: set high)
    "leader_term_noise": 5e-3,   # [image units / s] std of the G d measurement (eq. 15)
    "pixel_drift": 2e-3,         # [image units / sqrt(s)] process noise of the pixel's prediction
    "leader_term_drift": 0.2,    # [image units / s / sqrt(s)] how fast G d may change
}
"""The filter's noise levels, chosen on seeds 1000-1003 of ``random_leader`` ``segmented`` (never on the
comparison seeds): the steady Kalman gain is then about 0.016 a step on the pixel (a time constant of
about 6 s at dt 0.1) and 0.99 on G d, which is thus taken nearly as measured."""


class FilteredReferencePolicy:
    """Eq. (13) on a Kalman filter of the followed pixel and G d, predicted by eq. (12) with the sent command.

    Args:
        env: the environment (a :class:`~omniform_env.env.parallel.FormationEnv`, or anything with
            ``scenario``); its observations are in the summary layout (``oracle``,
            ``segmented``, ``image_segmented``), or ``features`` when ``env.obs_mode`` (or
            ``obs_mode=``) says so: then the perception pipeline turns them into the summary
            first, as for :class:`~omniform_env.policies.reference.FeedbackLinearizationPolicy`.
        pixel_noise, leader_term_noise, pixel_drift, leader_term_drift: the filter's noise levels
            (:data:`FILTER_DEFAULTS`).
        **reference: passed to :class:`~omniform_env.policies.reference.FeedbackLinearizationPolicy`
            (gains, action scale, saturation).

    Call it on the dict of observations (one filter row per follower, by its index in
    ``env.possible_agents``), or use :meth:`act` on an array ``(N, 15)`` whose rows stay the
    same followers from call to call.
    """

    def __init__(self, env: Any, *, pixel_noise: float = FILTER_DEFAULTS["pixel_noise"],
                 leader_term_noise: float = FILTER_DEFAULTS["leader_term_noise"],
                 pixel_drift: float = FILTER_DEFAULTS["pixel_drift"],
                 leader_term_drift: float = FILTER_DEFAULTS["leader_term_drift"], prediction: str = "flow",
                 **reference: Any):
        sc = getattr(env, "scenario", None)
        if sc is None:
            raise ValueError("FilteredReferencePolicy needs env= (its step dt, gains and action scale)")
        mode = reference.pop("obs_mode", getattr(env, "obs_mode", None))
        self.reference = FeedbackLinearizationPolicy(env, obs_mode=mode, **reference)
        # on features observations the perception pipeline runs first (the reference's own adapter)
        self.features = self.reference.features
        self.dt = float(sc.dt)
        if prediction not in PREDICTIONS:
            raise ValueError(f"unknown prediction {prediction!r} (available: {', '.join(PREDICTIONS)})")
        self.prediction = prediction
        given = {"pixel_noise": pixel_noise, "leader_term_noise": leader_term_noise,
                 "pixel_drift": pixel_drift, "leader_term_drift": leader_term_drift}
        self.noise = {name: check_real(value, name, low=0.0, low_open=True) for name, value in given.items()}
        n = self.noise
        r = np.repeat([n["pixel_noise"], n["leader_term_noise"]], 2) ** 2
        q = np.repeat([n["pixel_drift"], n["leader_term_drift"]], 2) ** 2 * self.dt
        self._R, self._Q = np.diag(r), np.diag(q)
        self._F = np.eye(4)
        if prediction == "command":  # p depends on g through eq. (12)
            self._F[0, 2] = self._F[1, 3] = self.dt
        self.agents = list(getattr(env, "possible_agents", []))
        self.reset()

    def reset(self, rows=None) -> None:
        """Forget every row (``rows=None``, each episode's start) or the given rows (a boolean mask or indices)."""
        if rows is None or not hasattr(self, "_state"):
            if self.features is not None:
                self.features.reset()
            self._state = np.zeros((0, 4))
            self._cov = np.zeros((0, 4, 4))
            self._started = np.zeros(0, dtype=bool)
            return
        self._started[np.asarray(rows)] = False

    def _grow(self, n: int) -> None:
        if n == len(self._started):
            return
        if n < len(self._started):
            raise ValueError(f"FilteredReferencePolicy tracks {len(self._started)} followers since its last reset, "
                             f"got observations of {n}; call reset() at each episode's start")
        extra = n - len(self._started)
        self._state = np.concatenate([self._state, np.zeros((extra, 4))])
        self._cov = np.concatenate([self._cov, np.zeros((extra, 4, 4))])
        self._started = np.concatenate([self._started, np.zeros(extra, dtype=bool)])

    def _measure(self, o: np.ndarray) -> np.ndarray:
        """The measurement vector (pixel, G d by eq. 15) of summary observations ``(N, 15)``."""
        p = o[:, SUMMARY_FIELDS["pixel"]]
        H, _ = interaction_matrices(p, self.reference.z_ground)
        g = o[:, SUMMARY_FIELDS["flow"]] - (H @ o[:, SUMMARY_FIELDS["own_motion"], None])[..., 0]
        return np.concatenate([p, g], axis=-1)

    def _step(self, obs, rows=None) -> np.ndarray:
        """Step the filter on summary observations ``(N, 15)``; returns them float64, cleaned of non-finite values.

        ``rows`` (a boolean mask, None: all): the rows that step; the others keep their state.
        """
        o = np.asarray(obs, dtype=np.float64)
        if self.features is not None and o.ndim == 2:               # features: the pipeline's summary first
            o = self.features(o)                                   # (one tracker row per follower, fixed)
        if o.ndim != 2 or o.shape[-1] != SUMMARY_SIZE:
            raise ValueError(f"FilteredReferencePolicy needs summary observations of shape (N, {SUMMARY_SIZE}), "
                             f"got shape {o.shape}")
        o = np.nan_to_num(o, nan=0.0, posinf=0.0, neginf=0.0)
        self._grow(len(o))
        keep = None if rows is None else (self._state.copy(), self._cov.copy(), self._started.copy())
        valid = o[:, SUMMARY_FIELDS["valid"].start] > 0.5
        z = self._measure(o)
        started = self._started
        s, P = self._state.copy(), self._cov.copy()
        if started.any():
            if self.prediction == "command":  # eq. (12): p <- p + dt (H(p) u_f + g), the command sent last step
                u = o[started][:, SUMMARY_FIELDS["last_command"]]
                Hu, _ = image_velocity_terms(s[started, :2], self.reference.z_ground, u, np.zeros((len(u), 3)))
                s[started, :2] += self.dt * (Hu + s[started, 2:])
            else:  # the followed robot's measured flow over the last step, where it was measured
                flow = o[started][:, SUMMARY_FIELDS["flow"]] * valid[started, None]
                s[started, :2] += self.dt * flow
            P[started] = self._F @ P[started] @ self._F.T + self._Q
        # update with the measurement where the robot is measured; a new row starts at it
        new = valid & ~started
        s[new], P[new] = z[new], self._R
        update = valid & started
        if update.any():
            S = P[update] + self._R
            K = np.linalg.solve(S, P[update]).transpose(0, 2, 1)  # P S^-1, both symmetric
            s[update] += (K @ (z[update] - s[update])[..., None])[..., 0]
            P[update] = P[update] - K @ P[update]
        self._state, self._cov = s, P
        self._started = started | valid
        if keep is not None:                                         # the rows that did not step: as they were
            others = ~np.asarray(rows, dtype=bool)
            self._state[others], self._cov[others], self._started[others] = (k[others] for k in keep)
        return o

    def filtered_observations(self, obs, rows=None) -> np.ndarray:
        """Step the filter and return the summary observations ``(N, 15)`` float32 with its estimates in them.

        The pixel is the filtered one, the error is it minus the desired pixel, the leader term
        is the filtered G d and the flow is eq. (12)'s ``H(p) u_f + G d`` with the own-motion
        estimate, so the fields agree with one another as in ``oracle`` observations; ``valid``
        says whether the filter has started. A learned policy can read them in place of the
        raw estimates: the filter is then a fixed memory in front of it.
        """
        o = self._step(obs, rows)
        s = self._state
        H, _ = interaction_matrices(s[:, :2], self.reference.z_ground)
        out = o.copy()
        out[:, SUMMARY_FIELDS["pixel"]] = s[:, :2]
        out[:, SUMMARY_FIELDS["error"]] = s[:, :2] - o[:, SUMMARY_FIELDS["desired"]]
        out[:, SUMMARY_FIELDS["leader_term"]] = s[:, 2:]
        out[:, SUMMARY_FIELDS["flow"]] = s[:, 2:] + (H @ o[:, SUMMARY_FIELDS["own_motion"], None])[..., 0]
        out[:, SUMMARY_FIELDS["valid"].start] = self._started
        return out.astype(np.float32)

    def act(self, obs, rows=None) -> np.ndarray:
        """Normalised actions ``(N, 2)`` float32 from summary observations ``(N, 15)``; the filter steps once.

        ``rows`` (a boolean mask, None: all): the rows that step; the others keep their state.
        """
        o = self._step(obs, rows)
        s = self._state
        u = feedback_linearization(s[:, :2], o[:, SUMMARY_FIELDS["desired"]], s[:, 2:], self.reference.k1,
                                   self.reference.k2, self.reference.z_ground, self.reference.det_eps)
        u = np.where(self._started[:, None], u, o[:, SUMMARY_FIELDS["last_command"]])
        limit = self.reference.limit
        return np.clip(u / self.reference.action_scale, -limit, limit).astype(np.float32)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not observations:
            return {}
        # every follower keeps its row for the episode; finished followers' rows are carried, not stepped
        full, present, index = fixed_rows(self.agents or sorted(observations), observations,
                                          "FilteredReferencePolicy")
        actions = self.act(full, None if present.all() else present)
        return {a: actions[index[a]] for a in observations}
