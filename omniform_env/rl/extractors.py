"""Permutation-invariant features extractors for stable-baselines3 on ``features`` observations.

A ``features`` observation (:mod:`omniform_env.env.layouts`) is a header of
``HEADER_SIZE`` numbers, then K tracked points of ``point_size`` numbers each
(pixel, m flows, valid flag). A row is a track slot (a track keeps its row while
it lives, a new track takes a random free row, a lost track's row is zeroed), so
the row index carries no label and the policy must not depend on it; the valid
rows lie anywhere among the K. :class:`DeepSetsExtractor` is a
Deep Sets / PointNet network (Zaheer et al. 2017, Qi et al. 2017):

    h_k = phi([s_p * point_k, s_h * header])       a shared MLP on every point (with the header as context)
    z   = [s_h * header, pool_{k: valid_k = 1} h_k]  masked mean and/or max over the valid points

so ``z`` is invariant to any permutation of the point rows, and padding rows
(valid flag 0) contribute nothing to it (whatever numbers they hold).

**Scaling instead of VecNormalize.** ``VecNormalize`` would shift and scale every
index on its own, turning the valid flag and the zero padding into running-mean
dependent numbers (and, a row index carrying no label, each index's statistics
are just the pooled statistics of all points). The features recipes therefore turn
observation normalisation off (``normalize.obs: false``) and the extractor
scales each field by a fixed factor (``pixel_scale``, ``flow_scale``,
``command_scale``): the flag is read raw, exactly 0 or 1.

**Ego flow** (``ego_flow: true``): each point also gets its newest flow minus the
flow eq. (14) predicts for the static ground from the last command, ``f - H(p) u``
(H from :func:`~omniform_env.geometry.camera.interaction_matrices`, ``z_ground``
from the scenario): about 0 on the ground, large on a moving robot.

Configured from the ``policy`` block of ``configs/ppo.yaml``::

    policy:
      features_extractor: deep_sets
      features_extractor_kwargs: {point_net: [32, 32], pooling: [mean, max], ...}

:func:`~omniform_env.rl.config.check_extractor_config` validates that block without torch;
:func:`extractor_policy_kwargs` turns it into SB3 ``policy_kwargs``.
"""

from __future__ import annotations

import numpy as np

from ..env.layouts import HEADER_FIELDS, HEADER_SIZE
from ..geometry.camera import interaction_matrices
from ..vision.config import SensorConfig, point_size
from .config import DEEP_SETS_DEFAULTS, EXTRACTORS, POOLINGS, ConfigError, check_extractor_config

__all__ = ["EXTRACTORS", "DEEP_SETS_DEFAULTS", "POOLINGS", "check_extractor_config", "extractor_policy_kwargs",
           "DeepSetsExtractor", "masked_pool"]  # noqa: F822 (DeepSetsExtractor: module __getattr__)


def extractor_policy_kwargs(policy: dict, sensor: SensorConfig, obs_mode: str, z_ground: float = -1.0) -> dict:
    """SB3 ``policy_kwargs`` entries for the ``policy`` block's extractor (``{}`` without one).

    The point count and size come from ``sensor`` (the layout of the observation),
    ``z_ground`` from the scenario (only ``ego_flow`` uses it); an extractor on
    another observation mode than ``features`` is refused.
    """
    kwargs = check_extractor_config(policy)
    if not kwargs:
        return {}
    if obs_mode != "features":
        raise ConfigError(f"policy.features_extractor {policy['features_extractor']!r} reads features "
                                   f"observations, but obs_mode is {obs_mode!r} (set obs_mode: features)")
    kwargs = dict(kwargs, num_points=int(sensor.max_features), point_size=int(point_size(sensor)))
    if kwargs.get("ego_flow"):
        kwargs["z_ground"] = float(z_ground)
    else:  # the kwargs of the extractors saved before ego_flow existed
        kwargs.pop("ego_flow", None)
    return {"features_extractor_class": _deep_sets_class(), "features_extractor_kwargs": kwargs}


def masked_pool(h, valid, pooling):
    """Pool per-point features ``h (n, K, c)`` over the rows with ``valid (n, K)`` true.

    ``mean``: sum of the valid rows / their number; ``max``: the largest valid row
    entry. Invalid rows contribute nothing (a world with no valid row gives 0).
    Returns ``(n, c * len(pooling))``.
    """
    import torch

    mask = valid.unsqueeze(-1)
    weight = mask.to(h.dtype)
    count = weight.sum(dim=1)
    out = []
    for p in pooling:
        if p == "mean":  # padding rows are multiplied by exactly 0
            out.append((h * weight).sum(dim=1) / count.clamp(min=1.0))
        else:
            top = h.masked_fill(~mask, -torch.inf).amax(dim=1)
            out.append(torch.where(count > 0, top, torch.zeros((), dtype=h.dtype)))
    return torch.cat(out, dim=-1)


_CLASS: dict[str, type] = {}


def _deep_sets_class() -> type:
    if "DeepSetsExtractor" not in _CLASS:
        _CLASS["DeepSetsExtractor"] = _build_deep_sets()
    return _CLASS["DeepSetsExtractor"]


def __getattr__(name: str):
    """``DeepSetsExtractor`` subclasses SB3's ``BaseFeaturesExtractor``: built on first access (extra ``train``)."""
    if name == "DeepSetsExtractor":
        return _deep_sets_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _build_deep_sets() -> type:
    import torch
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
    from torch import nn

    class DeepSetsExtractor(BaseFeaturesExtractor):
        """A shared per-point MLP pooled over the valid points, concatenated with the header (module docstring).

        Args:
            observation_space: ``Box((HEADER_SIZE + num_points * point_size,))``.
            num_points, point_size: K and the numbers per point (from the sensor block).
            point_net, pooling, activation, header_context, pixel_scale, flow_scale,
            command_scale: see :data:`DEEP_SETS_DEFAULTS`.

        Output ``(n, HEADER_SIZE + point_net[-1] * len(pooling))``.
        """

        def __init__(self, observation_space, num_points: int, point_size: int, point_net=(32,),
                     pooling=("mean", "max"), activation: str = "relu", header_context: bool = True,
                     pixel_scale: float = 1.0, flow_scale: float = 30.0, command_scale: float = 1.0,
                     ego_flow: bool = False, z_ground: float = -1.0):
            expected = HEADER_SIZE + num_points * point_size
            if observation_space.shape != (expected,):
                raise ConfigError(
                    f"DeepSetsExtractor: observations of shape {observation_space.shape}, but a header of "
                    f"{HEADER_SIZE} and {num_points} points of {point_size} give ({expected},): is obs_mode features "
                    f"with the same sensor block?")
            pooling = tuple(pooling)
            super().__init__(observation_space, HEADER_SIZE + int(point_net[-1]) * len(pooling))
            self.num_points, self.point_size, self.pooling = num_points, point_size, pooling
            self.header_context = header_context
            self.ego_flow, self.z_ground, self.flow_scale = bool(ego_flow), float(z_ground), float(flow_scale)
            act = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}[activation]
            # per-field input scales: point = pixel (2), flows (2m), valid (1, read raw, not scaled)
            point = torch.full((point_size - 1,), float(flow_scale))
            point[:2] = float(pixel_scale)
            header = torch.ones(HEADER_SIZE)
            header[HEADER_FIELDS["last_command"]] = float(command_scale)
            header[HEADER_FIELDS["frames"]] = 1.0 / max(1, (point_size - 3) // 2)  # frames / m
            self.register_buffer("point_scale", point)
            self.register_buffer("header_scale", header)
            layers, width = [], point_size - 1 + (HEADER_SIZE if header_context else 0) + (2 if ego_flow else 0)
            for w in point_net:
                layers += [nn.Linear(width, int(w)), act()]
                width = int(w)
            self.point_net = nn.Sequential(*layers)

        def forward(self, observations):
            n = observations.shape[0]
            header = observations[:, :HEADER_SIZE] * self.header_scale
            points = observations[:, HEADER_SIZE:].reshape(n, self.num_points, self.point_size)
            valid = points[..., -1] > 0.5
            x = points[..., :-1] * self.point_scale
            if self.ego_flow:
                x = torch.cat([x, self.flow_scale * self.ego_flow_residual(observations, points)], dim=-1)
            if self.header_context:
                x = torch.cat([x, header.unsqueeze(1).expand(n, self.num_points, HEADER_SIZE)], dim=-1)
            pooled = masked_pool(self.point_net(x), valid, self.pooling)
            return torch.cat([header, pooled], dim=-1)

        def ego_flow_residual(self, observations, points):
            """Each point's newest flow minus the ground's by eq. (14), ``f - H(p) u`` with u the last command.

            Near 0 on the static ground (u is the motion over the newest frame), large on a moving
            robot: what tells the followed robot's points from the ground's without the pipeline.
            H is an input, not learned: taken from :func:`interaction_matrices` on the detached pixels.
            """
            n = observations.shape[0]
            pixels = points[..., :2].detach().cpu().numpy().astype(np.float64)
            H = torch.as_tensor(interaction_matrices(pixels, self.z_ground)[0], dtype=points.dtype,
                                device=points.device)                                  # (n, K, 2, 2)
            u = observations[:, HEADER_FIELDS["last_command"]].reshape(n, 1, 2, 1)
            newest = points[..., self.point_size - 3:self.point_size - 1]               # flows: oldest first
            return newest - (H @ u)[..., 0]

    DeepSetsExtractor.__module__ = __name__
    DeepSetsExtractor.__qualname__ = "DeepSetsExtractor"
    return DeepSetsExtractor
