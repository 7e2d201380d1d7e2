"""A learned estimator of the followed robot from the tracked points alone: track memberships with memory.

The ``features`` observation gives a follower K track slots (pixel, m flows, valid) and, once at
reset, the followed robot's pixel (the cue). Which rows are that robot is never said again. The
perception pipeline finds out with a static-ground consensus, grouping and a rigid-motion check;
this estimator learns it instead, with a small per-row network and a memory that uses the
tracks' identity:

* per row, remembered from the last step: the row's membership (the probability that its track
  lies on the followed robot) and the track's age, both kept while the row holds the same track
  (valid in both steps: a track slot never changes track between two valid steps) and zero for a
  new track;
* per follower: the estimated pixel and flow of the followed robot, predicted over the step by the
  flow (``p + dt p'``), and started from the cue at reset.

Each step one shared network (the same for every row: permutation invariant, padding rows
masked) scores each valid row from its offset to the predicted pixel, its flows against the
predicted flow, whether it continues a track, its last membership and its age. The memberships
weigh the rows' pixels and newest flows into a measurement, which updates the estimate with a
learned constant gain (a learned first-order filter). The output is the summary layout that
``oracle`` observations use: the pixel, its flow, the own motion (the command sent last step, which
the follower knows), the image error, G d from eq. (15) on the estimates, valid (measured this
step) and the last command; so a policy trained on ``oracle`` observations can run behind it.

It is trained by supervision from the simulator (:func:`train_estimator`): which rows are the
followed robot (the sensor's track-to-point table, not in any observation) and the oracle
observation's pixel and flow. The labels are used only in training; running, it reads the
``features`` observation and nothing else. Used as the ``memory: {kind: estimator, path: ...}``
block of a policy (:mod:`omniform_env.rl.memory`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..env.layouts import HEADER_FIELDS, HEADER_SIZE, SUMMARY_FIELDS, SUMMARY_SIZE, point_size, summary_vector
from ..geometry.camera import interaction_matrices
from ..policies.rows import row_indices

__all__ = ["ESTIMATOR_DEFAULTS", "ESTIMATOR_TRAINING_DEFAULTS", "PointMembershipEstimator", "estimator_folder",
           "load_estimator", "save_estimator", "train_estimator", "evaluate_estimator"]

ESTIMATOR_DEFAULTS: dict[str, Any] = {
    "hidden": [64, 64],          # the shared per-row network's hidden widths
    "pixel_scale": 10.0,         # [1 / image unit] offsets to the predicted pixel, scaled to ~1
    "flow_scale": 30.0,          # [s / image unit] flows (their std is ~0.03 image units / s)
    "max_age": 30,               # [frames] a track's age enters as min(age, max_age) / max_age
    "point_size": 13,            # numbers per point row of the features layout: 2 m + 3 (m = sensor.window flows)
}
"""The network's shape and input scales (saved with the weights)."""

ESTIMATOR_TRAINING_DEFAULTS: dict[str, Any] = {
    "scenario": "random_leader",
    "num_worlds": 32,
    "rollouts": 60,              # each num_steps long, every world reset at its start
    "teacher_rollouts": 10,      # the first ones feed the true memberships and pixel back as the memory
    "action_noise": 0.3,         # behaviour: eq. (13) on the oracle observation + N(0, s^2), s ~ U(0, this) per world
    "learning_rate": 1.0e-3,
    "positive_weight": 4.0,      # the followed robot's rows are ~1 in 10 of the valid rows
    "pixel_loss": 1.0,           # weight of the estimate's squared error (scaled by pixel_scale)
    "flow_loss": 0.1,            # weight of the estimated flow's squared error (scaled by flow_scale)
    "seed": 0,
}
"""How :func:`train_estimator` trains (saved beside the weights)."""

_CHANNELS = 13
_PIXEL, _VALID = SUMMARY_FIELDS["pixel"], SUMMARY_FIELDS["valid"].start


def _torch():
    from ..extras import require

    require("torch", "train")
    import torch

    return torch


def _network(hidden: list[int]):
    torch = _torch()
    layers, width = [], _CHANNELS
    for h in hidden:
        layers += [torch.nn.Linear(width, int(h)), torch.nn.Tanh()]
        width = int(h)
    layers.append(torch.nn.Linear(width, 1))
    return torch.nn.Sequential(*layers)


class PointMembershipEstimator:
    """The estimator's network and its per-row memory (module docstring).

    Args:
        dt: the environment's step [s] (the prediction over one step).
        z_ground: the camera's ground-plane depth (eq. 15's G d on the estimates).
        settings: :data:`ESTIMATOR_DEFAULTS` overrides (the network's shape and scales).
        state_dict: trained weights (from :func:`load_estimator`); none: a fresh network.

    :meth:`step` takes ``features`` observations ``(B, D)``, one row per follower that stays the
    same follower from call to call, and returns their summary estimates ``(B, 15)`` float32;
    ``rows`` (a boolean mask or indices) limits which rows step (the others keep their memory).
    :meth:`reset` forgets every row, or some. A row whose observation carries the cue starts
    from it, so a reset world restarts by itself too.
    """

    def __init__(self, dt: float, z_ground: float, settings: dict | None = None, state_dict=None):
        torch = _torch()
        unknown = sorted(set(settings or {}) - set(ESTIMATOR_DEFAULTS))
        if unknown:
            raise ValueError(f"unknown estimator setting {unknown[0]!r} (allowed: {', '.join(ESTIMATOR_DEFAULTS)})")
        self.settings = dict(ESTIMATOR_DEFAULTS, **(settings or {}))
        self.dt, self.z_ground = float(dt), float(z_ground)
        self.net = _network(self.settings["hidden"])
        self.gains = torch.nn.Parameter(torch.zeros(2))           # logits of the pixel's and the flow's gain
        if state_dict is not None:
            self.load_state_dict(state_dict)
        self.reset()

    # ------------------------------------------------------------------ weights

    def parameters(self):
        return [*self.net.parameters(), self.gains]

    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "gains": self.gains.detach().clone()}

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        with _torch().no_grad():
            self.gains.copy_(state["gains"])

    # ------------------------------------------------------------------ memory

    def reset(self, rows=None) -> None:
        """Forget every row (``None``: the next :meth:`step` sizes the memory) or the given rows."""
        if rows is None or not hasattr(self, "_memory"):
            self._memory = self._last = None                 # the memory and the last output, sized by step()
            return
        if self._memory is None:                             # nothing stepped since the last full reset
            return
        idx = row_indices(rows, len(self._memory["seen"]))
        for value in self._memory.values():
            value[idx] = 0

    def _start(self, n: int, K: int) -> None:
        torch = _torch()
        if self._memory is not None:
            if self._memory["member"].shape != (n, K):
                raise ValueError(f"this estimator holds {self._memory['member'].shape[0]} rows of "
                                 f"{self._memory['member'].shape[1]} points since its last reset, got ({n}, {K}); "
                                 f"call reset() at each episode's start")
            return
        z = torch.zeros
        self._memory = {"member": z(n, K), "age": z(n, K), "was_valid": z(n, K, dtype=torch.bool),
                        "pixel": z(n, 2), "flow": z(n, 2), "seen": z(n, dtype=torch.bool)}

    # ------------------------------------------------------------------ one step

    def forward(self, obs, memory: dict):
        """One step on ``obs`` (a ``(B, D)`` tensor) from ``memory``: ``(memberships (B, K), valid rows (B, K),
        estimate)``, the estimate a dict of ``pixel``, ``flow`` (B, 2), ``measured``, ``seen`` (B,) and the
        next memory; differentiable in the network and the gains (the memory is taken as given)."""
        torch = _torch()
        s = self.settings
        B = obs.shape[0]
        header = obs[:, :HEADER_SIZE]
        pts = obs[:, HEADER_SIZE:].reshape(B, -1, int(s["point_size"]))   # pixel, m flows oldest first, valid
        pix = pts[..., 0:2]
        newest, older = pts[..., -3:-1], pts[..., -5:-3]
        valid = pts[..., -1] > 0.5
        cue = header[:, HEADER_FIELDS["cue_valid"].start] > 0.5
        # the cue restarts a row: its pixel, no flow, no membership
        pixel = torch.where(cue[:, None], header[:, HEADER_FIELDS["cue"]], memory["pixel"])
        flow = torch.where(cue[:, None], torch.zeros_like(memory["flow"]), memory["flow"])
        seen = memory["seen"] | cue
        was_valid = memory["was_valid"] & ~cue[:, None]
        continued = valid & was_valid
        age = torch.where(continued, memory["age"] + 1.0, torch.zeros_like(memory["age"]))
        last = torch.where(continued, memory["member"], torch.zeros_like(memory["member"]))
        prior = pixel + self.dt * flow * seen[:, None]
        offset = (pix - prior[:, None, :]) * s["pixel_scale"]
        x = torch.cat([offset, offset.norm(dim=-1, keepdim=True), (newest - flow[:, None, :]) * s["flow_scale"],
                       newest * s["flow_scale"], older * s["flow_scale"], continued[..., None].float(),
                       last[..., None], (age.clamp(max=s["max_age"]) / s["max_age"])[..., None],
                       seen[:, None, None].float().expand(-1, pix.shape[1], 1)], dim=-1)
        logits = self.net(x)[..., 0]
        m = torch.sigmoid(logits) * valid
        total = m.sum(-1)
        measured = total > 0.5
        w = m / total.clamp(min=1e-6)[:, None]
        p_meas = (w[..., None] * pix).sum(1)
        f_meas = (w[..., None] * newest).sum(1)
        gp, gf = torch.sigmoid(self.gains[0]), torch.sigmoid(self.gains[1])
        both, first = (measured & seen)[:, None], (measured & ~seen)[:, None]
        p_new = torch.where(both, prior + gp * (p_meas - prior), torch.where(first, p_meas, prior))
        f_new = torch.where(both, flow + gf * (f_meas - flow), torch.where(first, f_meas, flow))
        estimate = {"pixel": p_new, "flow": f_new, "measured": measured, "seen": seen | measured,
                    "logits": logits, "age": age, "header": header}
        return m, valid, estimate

    def remember(self, estimate: dict, member, valid) -> dict:
        """The next step's memory from a step's estimate and memberships (detached)."""
        return {"member": member.detach(), "age": estimate["age"].detach(), "was_valid": valid,
                "pixel": estimate["pixel"].detach(), "flow": estimate["flow"].detach(),
                "seen": estimate["seen"]}

    def summary(self, estimate: dict) -> np.ndarray:
        """The summary layout ``(B, 15)`` float32 of a step's estimate (the own motion: the last command)."""
        header = estimate["header"].detach().numpy().astype(np.float64)
        p = estimate["pixel"].detach().numpy().astype(np.float64)
        f = estimate["flow"].detach().numpy().astype(np.float64)
        own = header[:, HEADER_FIELDS["last_command"]]
        desired = header[:, HEADER_FIELDS["desired"]]
        r = np.linalg.norm(p, axis=-1, keepdims=True)
        H, _ = interaction_matrices(p * np.minimum(1.0, 0.99 / np.maximum(r, 1e-12)), self.z_ground)   # in the disk
        gd = f - (H @ own[..., None])[..., 0]                               # eq. (15) on the estimates
        return summary_vector(p, f, own, desired, gd, estimate["measured"].numpy(), own).astype(np.float32)

    def step(self, obs, rows=None) -> np.ndarray:
        """Summary estimates ``(B, 15)`` float32 of ``features`` observations ``(B, D)`` (class docstring)."""
        torch = _torch()
        from ..extras import one_torch_thread

        o = np.nan_to_num(np.asarray(obs, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        size = int(self.settings["point_size"])
        if o.ndim != 2 or o.shape[1] <= HEADER_SIZE or (o.shape[1] - HEADER_SIZE) % size:
            raise ValueError(f"the estimator reads features observations (B, {HEADER_SIZE} + K x {size}), "
                             f"got shape {o.shape}")
        n, K = len(o), (o.shape[1] - HEADER_SIZE) // size
        self._start(n, K)
        with one_torch_thread(), torch.no_grad():
            m, valid, est = self.forward(torch.from_numpy(o), self._memory)
            new = self.remember(est, m, valid)
            if rows is not None:                                     # the others keep their memory
                keep = np.ones(n, dtype=bool)
                keep[row_indices(rows, n)] = False
                keep_t = torch.from_numpy(keep)
                for key, value in new.items():
                    value[keep_t] = self._memory[key][keep_t]
            self._memory = new
            out = self.summary(est)
        if rows is not None:
            out[keep] = self._last[keep] if self._last is not None else 0
        self._last = out
        return out.copy()


# ----------------------------------------------------------------------------- files


def save_estimator(estimator: PointMembershipEstimator, folder, training: dict | None = None,
                   report: dict | None = None) -> Path:
    """Write ``estimator.pt`` (weights) and ``estimator.json`` (settings, dt, z_ground, training) into ``folder``."""
    torch = _torch()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    torch.save(estimator.state_dict(), folder / "estimator.pt")
    meta = {"settings": estimator.settings, "dt": estimator.dt, "z_ground": estimator.z_ground,
            "training": training or {}, "report": report or {}}
    (folder / "estimator.json").write_text(json.dumps(meta, indent=2) + "\n")
    return folder


def estimator_folder(folder) -> Path:
    """Where the estimator of ``folder`` is: the folder itself, or, for a relative
    ``baselines/pretrained/NAME`` that is not there (an installed package, another working folder),
    the shipped one of that name if there is one."""
    from .shipped import PRETRAINED_DIR

    folder = Path(folder)
    shipped = PRETRAINED_DIR / folder.name
    if not folder.is_dir() and not folder.is_absolute() and (shipped / "estimator.pt").is_file():
        return shipped
    return folder


def load_estimator(folder) -> PointMembershipEstimator:
    """The estimator saved in ``folder`` (:func:`estimator_folder`) by :func:`save_estimator`; a missing
    folder or file is an error naming it."""
    torch = _torch()
    folder = estimator_folder(folder)
    for name in ("estimator.pt", "estimator.json"):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"memory.path {str(folder)!r} holds no {name} (an estimator folder, written by "
                                    f"train_estimator)")
    meta = json.loads((folder / "estimator.json").read_text())
    state = torch.load(folder / "estimator.pt", weights_only=True)
    return PointMembershipEstimator(meta["dt"], meta["z_ground"], meta["settings"], state)


# ----------------------------------------------------------------------------- training


def _labels(batch) -> np.ndarray:
    """``(W F, K)`` bool: which track slots hold a point on each follower's followed robot (the simulator's table)."""
    sensor = batch.obs_model.tracker
    rows = sensor._row_point                                              # (W, F, K), -1 free
    owner = np.take(sensor._owner, np.maximum(rows, 0))
    return ((rows >= 0) & (owner == batch.world.parent[None, :, None])).reshape(-1, rows.shape[-1])


def _rollouts(settings: dict, rollout: int, batch, rng):
    """Reset every world of ``batch`` for rollout ``rollout``; the behaviour's per-world noise levels."""
    obs = batch.reset(seed=int(settings["seed"]) * 100_000 + rollout * batch.num_worlds)
    noise = rng.uniform(0.0, float(settings["action_noise"]), (batch.num_worlds, 1, 1))
    return obs, noise


def train_estimator(settings: dict | None = None, network: dict | None = None, out=None,
                    log=print) -> tuple[PointMembershipEstimator, dict]:
    """Train the estimator on rollouts of ``settings["scenario"]`` (:data:`ESTIMATOR_TRAINING_DEFAULTS`).

    Behaviour: eq. (13) on the oracle observation plus Gaussian action noise (a level per world), so the
    rollouts cover the formation's neighbourhood. Every step, every follower's features observation goes
    through the estimator from its own memory (the true one in the first ``teacher_rollouts`` rollouts);
    the loss is the weighted cross-entropy of the memberships on the valid rows plus ``pixel_loss`` times
    the squared error of the estimated pixel (scaled) where the robot is in view; one Adam step per
    environment step. Returns ``(estimator, record)``; with ``out`` saves both there.
    """
    torch = _torch()
    from ..env.batch import FormationBatch
    from ..env.modes import OracleObservation
    from ..policies.reference import FeedbackLinearizationPolicy

    cfg = dict(ESTIMATOR_TRAINING_DEFAULTS, **(settings or {}))
    unknown = sorted(set(cfg) - set(ESTIMATOR_TRAINING_DEFAULTS))
    if unknown:
        raise ValueError(f"unknown estimator training setting {unknown[0]!r} "
                         f"(allowed: {', '.join(ESTIMATOR_TRAINING_DEFAULTS)})")
    torch.manual_seed(int(cfg["seed"]))
    torch.set_num_threads(1)                    # a small network: more threads only contend
    rng = np.random.default_rng(int(cfg["seed"]))
    batch = FormationBatch(cfg["scenario"], int(cfg["num_worlds"]), "features")
    oracle = OracleObservation(batch.world)
    behaviour = FeedbackLinearizationPolicy(batch, obs_mode="oracle")
    sc = batch.scenario
    network = dict(network or {})
    network.setdefault("point_size", point_size(batch.obs_model.config))
    est = PointMembershipEstimator(sc.dt, batch.world.z_ground, network)
    opt = torch.optim.Adam(est.parameters(), lr=float(cfg["learning_rate"]))
    pos_w = torch.tensor(float(cfg["positive_weight"]))
    scale = float(est.settings["pixel_scale"])
    B, T, K = batch.num_worlds * batch.num_followers, int(sc.num_steps), batch.obs_model.config.max_features
    record = {"settings": cfg, "losses": [], "pixel_rmse": []}
    start = time.perf_counter()
    for r in range(int(cfg["rollouts"])):
        obs, noise = _rollouts(cfg, r, batch, rng)
        est.reset()
        est._start(B, K)
        teacher = r < int(cfg["teacher_rollouts"])
        losses, sq, count = [], 0.0, 0
        for _ in range(T):
            o = torch.from_numpy(np.ascontiguousarray(obs.reshape(B, -1), dtype=np.float32))
            truth = oracle.observe().reshape(B, SUMMARY_SIZE)
            labels = torch.from_numpy(_labels(batch))
            m, valid, e = est.forward(o, est._memory)
            bce = torch.nn.functional.binary_cross_entropy_with_logits(
                e["logits"], labels.float(), pos_weight=pos_w, reduction="none")
            loss = (bce * valid).sum() / valid.sum().clamp(min=1)
            in_view = torch.from_numpy(truth[:, _VALID] > 0.5) & e["measured"]
            if in_view.any():
                err = (e["pixel"][in_view] - torch.from_numpy(truth[in_view][:, _PIXEL])) * scale
                loss = loss + float(cfg["pixel_loss"]) * (err ** 2).sum(-1).mean()
                ferr = (e["flow"][in_view] - torch.from_numpy(truth[in_view][:, SUMMARY_FIELDS["flow"]]))
                loss = loss + float(cfg["flow_loss"]) * ((ferr * float(est.settings["flow_scale"])) ** 2).sum(-1).mean()
                sq += float((err.detach() ** 2).sum()) / scale ** 2
                count += int(in_view.sum())
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            nxt = est.remember(e, m, valid)
            if teacher:                          # the true memory: memberships, pixel and flow
                nxt["member"] = labels.float() * valid
                nxt["pixel"] = torch.from_numpy(truth[:, _PIXEL])
                nxt["flow"] = torch.from_numpy(truth[:, SUMMARY_FIELDS["flow"]])
                nxt["seen"] = torch.from_numpy(truth[:, _VALID] > 0.5)
            est._memory = nxt
            actions = behaviour.act(truth.reshape(batch.num_worlds, batch.num_followers, -1))
            actions = actions + noise * rng.standard_normal(actions.shape)
            obs, _, _, truncated = batch.step(np.clip(actions, -1.0, 1.0))
        record["losses"].append(float(np.mean(losses)))
        record["pixel_rmse"].append(float(np.sqrt(sq / max(count, 1))))
        if log is not None:
            log(f"rollout {r + 1}/{cfg['rollouts']}{' (teacher)' if teacher else ''}: loss {np.mean(losses):.4f}, "
                f"pixel rmse {record['pixel_rmse'][-1]:.2e}, gains {torch.sigmoid(est.gains).tolist()}, "
                f"{time.perf_counter() - start:.0f} s")
        record["seconds"] = time.perf_counter() - start
        if out is not None:                      # after every rollout: a stopped run keeps its last one
            save_estimator(est, out, training=cfg, report={k: v for k, v in record.items() if k != "settings"})
    return est, record


def evaluate_estimator(estimator: PointMembershipEstimator, scenario: str = "random_leader", seeds=range(100, 110),
                       transient: float = 10.0) -> dict:
    """The estimator's pixel error beside the perception pipeline's (``segmented``) on the same episodes.

    Two batches of the same seeds step in lockstep under the same actions (eq. 13 on the oracle
    observation), one in ``features`` (read by the estimator) and one in ``segmented`` (the
    pipeline); the sensor's draws are the same in both. Errors after ``transient`` seconds,
    where the followed robot is in view.
    """
    from ..env.batch import FormationBatch
    from ..env.modes import OracleObservation
    from ..policies.reference import FeedbackLinearizationPolicy

    seeds = list(seeds)
    if seeds != list(range(seeds[0], seeds[0] + len(seeds))):
        raise ValueError(f"seeds must be consecutive (world i of a batch is seed s + i), got {seeds}")
    features = FormationBatch(scenario, len(seeds), "features")
    segmented = FormationBatch(scenario, len(seeds), "segmented")
    oracle = OracleObservation(features.world)
    behaviour = FeedbackLinearizationPolicy(features, obs_mode="oracle")
    obs, seg = features.reset(seed=seeds[0]), segmented.reset(seed=seeds[0])
    estimator.reset()
    B = features.num_worlds * features.num_followers
    errors = {"estimator": [], "pipeline": []}
    lost = {"estimator": 0, "pipeline": 0}
    for t in range(int(features.scenario.num_steps)):
        truth = oracle.observe().reshape(B, SUMMARY_SIZE)
        estimates = {"estimator": estimator.step(obs.reshape(B, -1)), "pipeline": seg.reshape(B, -1)}
        if t * features.scenario.dt >= transient:
            view = truth[:, _VALID] > 0.5
            for name, est in estimates.items():
                ok = view & (est[:, _VALID] > 0.5)
                errors[name].append(np.linalg.norm(est[ok][:, _PIXEL] - truth[ok][:, _PIXEL], axis=-1))
                lost[name] += int((view & ~ok).sum())
        actions = behaviour.act(truth.reshape(features.num_worlds, features.num_followers, -1))
        obs, *_ = features.step(actions)
        seg, *_ = segmented.step(actions)
    out = {}
    for name, e in errors.items():
        e = np.concatenate(e)
        out[name] = {"pixel_error_mean": float(e.mean()), "pixel_error_median": float(np.median(e)),
                     "pixel_error_p95": float(np.quantile(e, 0.95)), "not_measured_in_view": lost[name],
                     "camera_steps": int(len(e) + lost[name])}
    return out
