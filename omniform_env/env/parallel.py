"""The PettingZoo ``ParallelEnv`` view of a :class:`~omniform_env.env.batch.FormationBatch` of one world."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..checks import check_real_array, check_reset_options, shown
from ..sim.scenario import Scenario
from ..sim.world import TERMINATION_REASONS, FormationWorld
from .batch import TaskSpec
from .layouts import SUMMARY_FIELDS, SUMMARY_LAYOUT, layout_table

__all__ = ["FormationEnv", "frames_per_second", "TERMINATION_NAMES"]

TERMINATION_NAMES: tuple[str, ...] = tuple(TERMINATION_REASONS[code] or "" for code in sorted(TERMINATION_REASONS))
"""Name of each ``termination_code`` of the infos, by code: ``""`` (running), then the reasons."""


def frames_per_second(dt: float) -> float | int:
    """``render_fps`` of a scenario stepping every ``dt`` seconds: one frame per step, in real time."""
    fps = 1.0 / dt
    return int(round(fps)) if abs(fps - round(fps)) < 1e-9 else fps


class FormationEnv(ParallelEnv):
    """Leader-follower formation control seen through paracatadioptric cameras.

    ====================  ===========================================================
    Agents                ``follower_0`` ... ``follower_{F-1}`` (the scenario's followers)
    Action space          ``Box(-1, 1, (2,), float32)``: normalised (v_f, omega_f)
    Observation space     ``Box(-inf, inf, (D,), float32)``, D set by ``obs_mode``
    Parallel API          yes; a view of a :class:`FormationBatch` of one world
    Registered ids        ``omniform_env/VFormation-v0``, ``Column-v0``, ``Wedge-v0``,
                          ``RandomLeader-v0`` (see :mod:`omniform_env.env.registration`)
    ====================  ===========================================================

    Each follower is a unicycle (eq. 10) with a paracatadioptric camera (eq. 1)
    and keeps the robot it follows (the leader or another follower) at a desired
    pixel (r_d cos alpha_d, r_d sin alpha_d).

    **Observation** (``obs_mode="oracle"``, D = 15): what a perfect camera gives,
    never the world state:

{summary_table}

    Lengths are in mirror heights (Z_ground = -1 by default). Other modes are in
    :data:`omniform_env.env.modes.OBSERVATION_MODES`.

    **Action**: ``a`` in [-1, 1]^2, command ``(v_f, omega_f) = a * (v_max, omega_max)``.
    With ``actuators.limits: true`` actions are clipped to the box; with ``false``
    (the paper's unsaturated V-formation) larger actions are applied as scaled.
    NaN or infinite actions raise ``ValueError`` naming the follower; an action for
    an unknown agent name is an error, one for an already finished agent is ignored.
    Without limits the applied action is clipped to +-:data:`~omniform_env.env.batch.ACTION_BOUND`.

    **State** (:meth:`state`, :attr:`state_space`, for a centralised critic):
    ``Box(-inf, inf, (7 N + 1,), float32)`` for N robots, ground truth by robot
    (:class:`~omniform_env.env.batch.FormationBatch`): robot ``j`` (leaders first)
    at ``[7 j, 7 j + 7)`` = X, Y, cos theta, sin theta, v, omega, alive; then the
    episode's progress t / duration at ``7 N``.

    **Reward**: ``-||e|| - effort_weight * ||a||^2`` (shaping options ``reward.error_shape``,
    ``error_scale``, ``precision_bonus``: see :class:`FormationBatch`), minus ``termination_penalty``
    on the step a follower terminates (see :class:`FormationBatch`).

    **Episode end**: truncation of every follower at the scenario's ``duration``;
    termination of a follower when its followed robot leaves the sensor annulus
    (``lost_horizon``: r >= r_max; ``lost_blind``: r < r_min) or on ``collision``,
    each switchable in the scenario's ``termination`` block. A terminated
    follower stands still; ``infos[agent]["termination_code"]`` says why.

    **Infos** (a fresh dict per agent and call, :meth:`FormationBatch.infos`), numbers only, so
    that any wrapper (TorchRL's ``PettingZooWrapper``, SuperSuit) can type them: ``image_error``
    (float), ``world_error`` (float, distance to the desired slot in the followed robot's frame),
    ``pose`` ((3,) float, x, y, theta), ``command`` ((2,) float, v_f, omega_f applied), ``time``
    (float [s]) and ``termination_code`` (int: 0 while the follower runs, else the code of its
    reason). The names are :attr:`termination_reasons` (``env.termination_reasons[code]``:
    ``""`` for 0, then ``"lost_horizon"``, ``"lost_blind"``, ``"collision"``), also given by
    :meth:`termination_reason`.

    **Arguments**: ``scenario`` (a shipped name, a YAML path, a mapping, a
    :class:`~omniform_env.sim.scenario.Scenario` or a :class:`~omniform_env.env.batch.TaskSpec`),
    ``obs_mode``, ``render_mode`` (``"rgb_array"`` or ``"human"``) and scenario keys as
    overrides (``dt=0.1``, ``actuators={"limits": True}``); unknown keys raise an error.

    **Rendering**: ``metadata["render_fps"]`` is ``1 / dt`` of the scenario (one frame
    per step, real time).

    **Seeding**: ``reset(seed=s)`` (None or an integer >= 0) seeds the world's own
    generator (``options`` has no effect: a non-empty mapping warns, anything else but None is an
    error); a batch seeded ``s`` runs this env's episodes in its world 0, and those
    of an env seeded ``s + i`` in its world ``i``.

    **Version history**: v0: initial release (infos carry ``termination_code``, an int, where
    earlier builds had a ``termination_reason`` name that was None while running).
    """

    __doc__ = __doc__.replace("{summary_table}", layout_table(SUMMARY_LAYOUT))

    metadata = {"render_modes": ["human", "rgb_array"], "name": "omniform_env_v0", "render_fps": 20,
                "is_parallelizable": True}

    def __init__(self, scenario: str | Scenario | dict | TaskSpec = "v_formation", *, obs_mode: str | None = None,
                 render_mode: str | None = None, **overrides: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r} (available: human, rgb_array)")
        self.batch = TaskSpec.of(scenario, obs_mode, **overrides).batch(1)
        self.scenario = self.batch.scenario
        self.render_mode = render_mode
        self.possible_agents = [f.name for f in self.scenario.followers]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        obs_space = self.batch.obs_model.space()
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in self.possible_agents}
        self.metadata = dict(self.metadata, name=f"omniform_env/{self.scenario.task_id}",
                             render_fps=frames_per_second(self.scenario.dt))
        self.state_space = self.batch.state_space
        self._renderer = None
        self._trail: list[np.ndarray] = []

    # PettingZoo asks for these as methods; the spaces are cached and equal for every follower
    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    @property
    def world(self) -> FormationWorld:
        return self.batch.world

    @property
    def obs_mode(self) -> str:
        return self.batch.obs_mode

    def state(self) -> np.ndarray:
        """The global state ``(7 N + 1,)`` float32 (class docstring, **State**)."""
        return self.batch.state()[0]

    def reset(self, seed: int | None = None, options: dict | None = None):
        check_reset_options(options)
        obs = self.batch.reset(seed=seed)[0]
        self.agents = list(self.possible_agents)
        self._trail = [self.world.poses[0].copy()]
        self._last_obs = obs
        infos = self._infos(self.agents)
        return {a: obs[self._index[a]] for a in self.agents}, infos

    def step(self, actions: dict[str, Any]):
        batch, index = self.batch, self._index
        batch.check_running()
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict of agent name -> action, got {shown(actions)}")
        if not actions.keys() <= index.keys():                  # the check of each name, in one set comparison
            unknown = [a for a in actions if a not in index]
            raise ValueError(f"action for unknown agent {unknown[0]!r} (agents: {self.possible_agents})")
        live = self.agents
        missing = [a for a in live if a not in actions]
        if missing:
            raise ValueError(f"no action for live agent {missing[0]!r}")
        full = np.zeros((1, batch.num_followers, 2))
        rows = full[0]
        for agent in live:  # actions for already finished agents are ignored
            value = actions[agent]
            if type(value) is np.ndarray and value.shape == (2,) and value.dtype.kind in "fiu":
                rows[index[agent]] = value      # the checks of check_real_array, without its call
            else:
                rows[index[agent]] = check_real_array(value, (2,), f"action of {agent}")
        obs, reward, ended, truncated = batch.step(full)   # NaN or inf: ValueError naming the follower
        obs, reward, ended, cut = obs[0], reward.tolist()[0], ended.tolist()[0], bool(truncated.item(0))
        observations = {a: obs[index[a]] for a in live}      # obs: an array, or an ObservationDict (image modes)
        if live == self.possible_agents:   # everyone running (the common case): values in agent order
            rewards, terminations = dict(zip(live, reward)), dict(zip(live, ended))
        else:
            rewards = {a: reward[index[a]] for a in live}
            terminations = {a: ended[index[a]] for a in live}
        truncations = dict.fromkeys(live, cut)
        infos = self._infos(live)
        self.agents = [] if cut else [a for a in live if not terminations[a]]
        self._last_obs = obs
        if self.render_mode is not None:
            self._trail.append(self.world.poses[0].copy())
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    termination_reasons = TERMINATION_NAMES
    """Name of each ``infos[agent]["termination_code"]``, by code (``""``: still running)."""

    def termination_reason(self, code: int) -> str | None:
        """The reason name of a ``termination_code`` (None for 0, a follower still running)."""
        if isinstance(code, bool) or not isinstance(code, (int, np.integer)) or not 0 <= code < len(TERMINATION_NAMES):
            raise ValueError(f"unknown termination_code {shown(code)} (codes: 0..{len(TERMINATION_NAMES) - 1})")
        return TERMINATION_REASONS[int(code)]

    def _infos(self, agents: list[str]) -> dict[str, dict]:
        # the numbers of FormationBatch.infos (one world: row i is follower i), the reason as its code
        table = self.batch.info_table()
        rows, pose, command, codes = table.tolist(), table[:, 2:5], table[:, 5:7], self.world.reason.tolist()[0]
        out, index = {}, self._index
        for a in agents:
            i = index[a]
            r = rows[i]
            out[a] = {"image_error": r[0], "world_error": r[1], "pose": pose[i], "command": command[i], "time": r[7],
                      "termination_code": codes[i]}
        return out

    def render(self):
        if self.render_mode is None:
            return None
        from .rendering import FormationRenderer

        if self._renderer is None:
            self._renderer = FormationRenderer(self.scenario, human=self.render_mode == "human",
                                               fps=self.metadata["render_fps"])
        obs = getattr(self, "_last_obs", None)
        measured = obs[:, SUMMARY_FIELDS["pixel"]] if obs is not None and self.batch.obs_model.summary_layout else None
        frame = self._renderer.draw(self.world, np.asarray(self._trail or [self.world.poses[0]]),
                                    self.world.followed_pixel()[0], measured, obs_model=self.batch.obs_model)
        return frame if self.render_mode == "rgb_array" else None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
