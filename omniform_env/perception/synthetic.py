"""Synthetic multibody optical-flow scenes for testing and benchmarking segmentation.

One follower's camera sees static floor points (Z = Z_ground) and points on the
footprints of moving robots (at ground height, so the ground-plane constraint of
eq. 12 holds for every point). In each frame j = 1..m every motion group has its
own velocity relative to the camera, (Omega_j, V_j) of eq. (2), built from
unicycle velocities by eq. (11); pixels are those of the zero-th frame, as in the
infinitesimal model of section 2.3 (eq. 3).
"""

from __future__ import annotations

import copy
import inspect
import time
from dataclasses import dataclass

import numpy as np

from ..geometry.camera import (
    back_project_to_ground,
    ground_depth,
    ground_distance_to_image_radius,
    image_radius_to_ground_distance,
    planar_flow,
    project,
)
from .segmentation import SEGMENTATION_METHODS, flow_matrix, misclassification_rate, segment_motions

__all__ = [
    "FlowScene", "synthetic_flow_scene", "place_robots", "score_methods", "summarise_scores",
    "BENCHMARK_DEFAULTS", "resolve_benchmark_config", "segmentation_trials", "segmentation_benchmark",
]


@dataclass(frozen=True)
class FlowScene:
    """A synthetic scene. ``n`` points, ``m`` frames, ``k`` motions (background + robots).

    ``pixels`` (n, 2); ``flows`` (n, m, 2) measured (noise added), ``true_flows``
    noise-free; ``labels`` (n,) ground truth, 0 = background; ``follower_motion``
    (m, 2) the follower's (v_f, omega_f) per frame; ``robot_pixels`` (k - 1, 2)
    image of each robot's centre; ``apparent_radius`` (k - 1,) its footprint's
    image radius (approximate: ground radius times d r / d rho at the centre).
    """

    pixels: np.ndarray
    flows: np.ndarray
    true_flows: np.ndarray
    labels: np.ndarray
    follower_motion: np.ndarray
    robot_pixels: np.ndarray
    apparent_radius: np.ndarray
    z_ground: float

    @property
    def W(self) -> np.ndarray:
        """The optical-flow matrix of eq. (3), (n, 2m)."""
        return flow_matrix(self.flows)


def place_robots(rng: np.random.Generator, n_robots: int, robot_radius: float, robot_distance, r_min: float,
                 r_max: float, z_ground: float) -> np.ndarray:
    """``(n_robots, 2)`` robot centres on the floor (follower frame), footprints disjoint, all inside the annulus.

    Distances uniform in ``robot_distance`` clipped to where a whole footprint is
    seen (``r_min <= r < r_max``), bearings uniform; rejection sampling (tiny counts).
    """
    zg = float(z_ground)
    rho_lo = max(float(image_radius_to_ground_distance(r_min, zg)) + robot_radius, robot_distance[0])
    rho_hi = min(float(image_radius_to_ground_distance(r_max, zg)) - robot_radius, robot_distance[1])
    if n_robots and rho_hi <= rho_lo:
        raise ValueError("robot_radius too large for the annulus")
    centres = []
    for _ in range(1000 * max(n_robots, 1)):
        if len(centres) == n_robots:
            break
        rho, phi = rng.uniform(rho_lo, rho_hi), rng.uniform(-np.pi, np.pi)
        c = np.array([rho * np.cos(phi), rho * np.sin(phi)])
        if all(np.linalg.norm(c - o) > 2.2 * robot_radius for o in centres):
            centres.append(c)
    if len(centres) < n_robots:
        raise ValueError("could not place the robots without overlap")
    return np.asarray(centres).reshape(n_robots, 2)


def score_methods(out: dict, W: np.ndarray, labels: np.ndarray, pixels: np.ndarray, z_ground: float, methods,
                  known_k: bool, seed: int) -> None:
    """Segment one scene's flow matrix ``W`` with each method, timed; append to ``out[method]``.

    ``out[method]`` holds lists ``error`` (misclassification against ``labels``),
    ``time_ms`` and ``k_correct`` (the number of motions found right). ``known_k``:
    give the methods the true number of motions.
    """
    k_true = int(labels.max()) + 1
    for m in methods:
        t0 = time.perf_counter()
        lab = segment_motions(W, k_true if known_k else None, method=m, pixels=pixels, z_ground=z_ground, rng=seed)
        out[m]["time_ms"].append(1e3 * (time.perf_counter() - t0))
        out[m]["error"].append(misclassification_rate(labels, lab))
        out[m]["k_correct"].append(float(lab.max() + 1 == k_true))


def summarise_scores(out: dict) -> dict:
    """Per method: mean and largest error, median time [ms], share of scenes with the right number of motions."""
    return {m: {"error": float(np.mean(v["error"])), "error_max": float(np.max(v["error"])),
                "time_ms": float(np.median(v["time_ms"])), "k_correct": float(np.mean(v["k_correct"]))}
            for m, v in out.items()}


def synthetic_flow_scene(rng=None, *, n_background: int = 300, n_robots: int = 2,
                         points_per_robot: int = 20, robot_radius: float = 0.25,
                         num_frames: int = 5, flow_noise: float = 0.005,
                         z_ground: float = -1.0, r_min: float = 0.2, r_max: float = 0.9,
                         follower_speed: float = 0.5, robot_speed: tuple = (0.2, 0.8),
                         robot_distance: tuple = (1.5, 4.0),
                         turn_rate: float = 0.3, velocity_jitter: float = 0.25,
                         occlude: bool = True) -> FlowScene:
    """Draw one scene.

    Floor points are uniform over the image annulus ``r_min < |p| < r_max``
    (roughly what a feature detector gives); each robot is a disk of
    ``robot_radius`` (mirror heights) on the floor, centred at a ground distance
    in ``robot_distance`` (and inside the annulus; the V-formation's is 2.83), with ``points_per_robot`` points uniform
    on it; floor points under a robot are hidden when ``occlude``. Robot disks do
    not overlap. Velocities per frame: follower v = ``follower_speed`` + jitter,
    omega = ``turn_rate`` N(0, 1); robot k has a nominal speed uniform in
    ``robot_speed``, a random heading, and the same per-frame jitter
    (``velocity_jitter`` N(0, 1) on v, ``turn_rate`` N(0, 1) on omega). Flow
    noise: i.i.d. Gaussian of std ``flow_noise`` (image units per unit time) on
    each component.
    """
    rng = np.random.default_rng(rng)
    m, zg = int(num_frames), float(z_ground)
    if n_background < 0 or n_robots < 0 or points_per_robot < 1 or m < 1:
        raise ValueError("n_background, n_robots >= 0; points_per_robot, num_frames >= 1")
    if not 0.0 <= r_min < r_max < 1.0:
        raise ValueError(f"need 0 <= r_min < r_max < 1, got {r_min}, {r_max}")

    # robots: centres on the floor, in the follower frame, footprints disjoint
    centres = place_robots(rng, n_robots, robot_radius, robot_distance, r_min, r_max, zg)

    # floor points uniform in the image annulus
    r = np.sqrt(rng.uniform(r_min ** 2, r_max ** 2, n_background))
    a = rng.uniform(-np.pi, np.pi, n_background)
    bg = np.stack([r * np.cos(a), r * np.sin(a)], -1)
    if occlude and n_robots:
        ground = back_project_to_ground(bg, zg)[:, :2]
        hidden = (np.linalg.norm(ground[:, None] - centres[None], axis=-1) < robot_radius).any(1)
        bg = bg[~hidden]

    # robot footprint points
    rr = robot_radius * np.sqrt(rng.uniform(0, 1, (n_robots, points_per_robot)))
    aa = rng.uniform(-np.pi, np.pi, (n_robots, points_per_robot))
    foot = centres[:, None] + np.stack([rr * np.cos(aa), rr * np.sin(aa)], -1)
    foot3 = np.concatenate([foot, np.full(foot.shape[:-1] + (1,), zg)], -1)
    robot_px = project(foot3).reshape(-1, 2)

    pixels = np.concatenate([bg, robot_px])
    labels = np.concatenate([np.zeros(len(bg), np.int64),
                             np.repeat(np.arange(1, n_robots + 1), points_per_robot)])

    # per-frame velocities -> relative (Omega_z, V) of each group, eq. (11)
    v_f = follower_speed + velocity_jitter * rng.standard_normal(m)
    w_f = turn_rate * rng.standard_normal(m)
    v_l = rng.uniform(*robot_speed, (n_robots, 1)) + velocity_jitter * rng.standard_normal((n_robots, m))
    w_l = turn_rate * rng.standard_normal((n_robots, m))
    head = rng.uniform(-np.pi, np.pi, (n_robots, 1))
    cx, cy = centres[:, :1], centres[:, 1:]
    F_lf = np.stack([np.cos(head) * v_l + cy * w_l, np.sin(head) * v_l - cx * w_l], -1)   # eq. (11)
    omega = np.concatenate([-w_f[None], w_l - w_f[None]])                  # (k, m)
    V = np.concatenate([np.stack([-v_f, np.zeros(m)], -1)[None],
                        F_lf + np.stack([-v_f, np.zeros(m)], -1)[None]])       # (k, m, 2)

    lam = ground_depth(pixels, zg)
    true_flows = planar_flow(pixels[:, None], lam[:, None], omega[labels], V[labels])
    flows = true_flows + flow_noise * rng.standard_normal(true_flows.shape)

    c_px = project(np.concatenate([centres, np.full((n_robots, 1), zg)], -1)).reshape(n_robots, 2)
    rho_c = np.linalg.norm(centres, axis=-1)
    drdrho = (ground_distance_to_image_radius(rho_c + 1e-6, zg)
              - ground_distance_to_image_radius(rho_c - 1e-6, zg)) / 2e-6
    return FlowScene(pixels=pixels, flows=flows, true_flows=true_flows, labels=labels,
                     follower_motion=np.stack([v_f, w_f], -1), robot_pixels=c_px,
                     apparent_radius=robot_radius * drdrho, z_ground=zg)


# ----------------------------------------------------------------------------- benchmark


SCENE_KEYS = frozenset(k for k in inspect.signature(synthetic_flow_scene).parameters if k != "rng")

BENCHMARK_DEFAULTS = {
    "methods": ["paper", "shape_interaction", "ego_consensus"],
    "seeds": 10,
    "seed_start": 0,
    "scene": {"flow_noise": 0.005, "num_frames": 5, "n_robots": 2, "robot_radius": 0.25},
    "sweeps": {
        "flow_noise": [0.0, 0.0025, 0.005, 0.01, 0.02],
        "num_frames": [3, 5, 8, 12],
        "n_robots": [1, 2, 3],
        "robot_radius": [0.1, 0.25, 0.5],
    },
}


def resolve_benchmark_config(overrides: dict | None = None) -> dict:
    """:data:`BENCHMARK_DEFAULTS` updated by ``overrides``; unknown keys raise ``ValueError`` naming them."""

    cfg = copy.deepcopy(BENCHMARK_DEFAULTS)
    for key, value in (overrides or {}).items():
        if key not in cfg:
            raise ValueError(f"unknown benchmark key {key!r} (allowed: {', '.join(cfg)})")
        cfg[key] = dict(cfg[key], **value) if key == "scene" else value
    for name in list(cfg["scene"]) + list(cfg["sweeps"]):
        if name not in SCENE_KEYS:
            raise ValueError(f"unknown scene key {name!r} (allowed: {', '.join(sorted(SCENE_KEYS))})")
    for method in cfg["methods"]:
        if method not in SEGMENTATION_METHODS:
            raise ValueError(f"unknown method {method!r} (allowed: {', '.join(SEGMENTATION_METHODS)})")
    if int(cfg["seeds"]) < 1:
        raise ValueError(f"seeds must be >= 1, got {cfg['seeds']!r}")
    return cfg


def segmentation_trials(methods, scene: dict, seeds, known_k: bool = False) -> dict:
    """Run every method on the scenes ``synthetic_flow_scene(seed, **scene)``.

    Returns ``{method: {"error": mean misclassification, "error_max", "time_ms": mean time per
    call (median), "k_correct": fraction of scenes whose number of motions came out right}}`` plus
    ``"apparent_radius"`` (mean image radius of the robots) and ``"points"`` (mean n).
    With ``known_k`` the true number of motions is passed to the methods.
    """
    out = {m: {"error": [], "time_ms": [], "k_correct": []} for m in methods}
    radius, points = [], []
    warm = synthetic_flow_scene(0, **scene)
    for m in methods:                                             # first LAPACK calls are slow: untimed
        segment_motions(warm.W, method=m, pixels=warm.pixels, z_ground=warm.z_ground, rng=0)
    for seed in seeds:
        sc = synthetic_flow_scene(seed, **scene)
        radius.extend(sc.apparent_radius.tolist())
        points.append(len(sc.labels))
        score_methods(out, sc.W, sc.labels, sc.pixels, sc.z_ground, methods, known_k, seed)
    res = summarise_scores(out)
    res["apparent_radius"] = float(np.mean(radius)) if radius else 0.0
    res["points"] = float(np.mean(points))
    return res


def segmentation_benchmark(config: dict | None = None) -> dict:
    """The whole benchmark: the base scene (k estimated and k known) and one-factor sweeps.

    ``config``: overrides of :data:`BENCHMARK_DEFAULTS` (see :func:`resolve_benchmark_config`).
    Returns ``{"config": resolved, "base": trials, "base_known_k": trials,
    "sweeps": {name: [{"value": v, **trials}, ...]}}``.
    """
    cfg = resolve_benchmark_config(config)
    seeds = range(int(cfg["seed_start"]), int(cfg["seed_start"]) + int(cfg["seeds"]))
    result = {"config": cfg,
              "base": segmentation_trials(cfg["methods"], cfg["scene"], seeds),
              "base_known_k": segmentation_trials(cfg["methods"], cfg["scene"], seeds, known_k=True),
              "sweeps": {}}
    for name, values in cfg["sweeps"].items():
        result["sweeps"][name] = [
            {"value": v, **segmentation_trials(cfg["methods"], dict(cfg["scene"], **{name: v}), seeds)}
            for v in values]
    return result
