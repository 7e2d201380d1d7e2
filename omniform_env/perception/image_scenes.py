"""The segmentation benchmark's scenes seen through the camera: rendered, tracked, segmented.

:func:`image_flow_scene` draws a scene as :func:`~omniform_env.perception.synthetic.synthetic_flow_scene`
does (one follower's camera, floor, robots' footprints at ground height, per-frame
unicycle velocities with the same distributions), but then renders the m + 1
frames (:mod:`omniform_env.vision.render`) and measures the flows with
:class:`~omniform_env.perception.flow.ImageFlowTracker`: the points are the tracker's
corners, the flows what Lucas-Kanade measured, and the ground-truth label of a
point is the robot whose footprint its ray meets in the last frame (0: the floor).
:func:`image_segmentation_trials` runs the segmentation methods on them, as
:func:`~omniform_env.perception.synthetic.segmentation_trials` does on the simulated flows.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np

from ..geometry.camera import back_project_to_ground, interaction_matrices
from ..geometry.kinematics import integrate_unicycle
from ..numerics import chi2_quantiles
from ..vision.config import SensorConfig
from ..vision.render import ImageRenderer
from .estimators import static_ground_consensus
from .flow import ImageFlowTracker
from .segmentation import flow_matrix, misclassification_rate, segment_motions
from .synthetic import FlowScene, place_robots, summarise_scores
from .tracker import track_geometry

__all__ = ["image_flow_scene", "image_segmentation_trials", "calibrate_flow_noise", "SCENE_IMAGE_SIZE",
           "SCENE_FB_MAX_PX", "NOISE_QUANTILE"]

SCENE_IMAGE_SIZE = 1024
"""The scenes' image side [pixels]: a robot of radius 0.25 at 4 mirror heights is 12 x 40 pixels
(6 x 20 at 512, where most of its corners' windows hold floor too)."""
NOISE_QUANTILE = 0.99
""":func:`calibrate_flow_noise` takes the noise scale below which this share of the floor's tracks fall."""
SCENE_FB_MAX_PX = 0.2
"""The scenes' forward-backward threshold [pixels of a SCENE_IMAGE_SIZE image; 0.1 px at 512]: it drops
the tracks whose window straddles two motions (a robot's rim) and the floor's heavy tail of flow
errors, which the consensus would otherwise call motions."""


def image_flow_scene(rng=None, *, n_robots: int = 2, robot_radius: float = 0.25, num_frames: int = 5,
                     z_ground: float = -1.0, r_min: float = 0.2, r_max: float = 0.9, follower_speed: float = 0.5,
                     robot_speed: tuple = (0.2, 0.8), robot_distance: tuple = (1.5, 4.0), turn_rate: float = 0.3,
                     velocity_jitter: float = 0.25, size: int = SCENE_IMAGE_SIZE, dt: float = 0.05,
                     max_features: int = 256, footprint: str = "texture",
                     fb_max_px: float | None = None, supersample: int = 4) -> FlowScene:
    """One rendered scene: tracked points, their measured flows over ``num_frames`` frames, true labels.

    Scene parameters as :func:`~omniform_env.perception.synthetic.synthetic_flow_scene`;
    ``size``: image side [pixels]; ``dt``: seconds per frame; ``footprint``: the
    robots' pattern (:class:`~omniform_env.vision.render.ImageRenderer`);
    ``fb_max_px``: the tracker's forward-backward threshold [pixels] (None:
    :data:`SCENE_FB_MAX_PX` scaled to ``size``); ``supersample``: samples per pixel side on the
    robots. The robots are
    footprints only (no bodies: the synthetic scenes have none). ``pixels`` of the
    returned scene are the tracks' midpoints per frame, ``(n, m, 2)``;
    ``true_flows`` are zero (unknown: the truth here is the labels).
    """
    rng = np.random.default_rng(rng)
    m, zg = int(num_frames), float(z_ground)
    centres = place_robots(rng, n_robots, robot_radius, robot_distance, r_min, r_max, zg)
    v_f = follower_speed + velocity_jitter * rng.standard_normal(m)
    w_f = turn_rate * rng.standard_normal(m)
    v_l = rng.uniform(*robot_speed, (n_robots, 1)) + velocity_jitter * rng.standard_normal((n_robots, m))
    w_l = turn_rate * rng.standard_normal((n_robots, m))
    head = rng.uniform(-np.pi, np.pi, n_robots)

    # robot 0 carries the camera (at the origin, heading along X, at frame 0); robots 1..k move on their own
    poses = np.zeros((m + 1, 1 + n_robots, 3))
    poses[0, 1:, :2], poses[0, 1:, 2] = centres, head
    inputs = np.concatenate([np.stack([v_f, w_f], -1)[None], np.stack([v_l, w_l], -1)])   # (1 + k, m, 2)
    for j in range(m):
        poses[j + 1] = integrate_unicycle(poses[j], inputs[:, j], dt)
    scene = SimpleNamespace(z_ground=zg, r_min=r_min, robot_radius=robot_radius)
    renderer = ImageRenderer(scene, [0], size, body_height=0.0, interpolation="bilinear",
                             supersample=supersample, footprint=footprint)
    frames = renderer.render(poses)[:, 0]                                       # (m + 1, S, S)
    if fb_max_px is None:
        fb_max_px = SCENE_FB_MAX_PX * size / SCENE_IMAGE_SIZE
    config = SensorConfig.from_dict({"window": m, "max_features": max_features})
    tracker = ImageFlowTracker(config, size, dt, r_min, r_max, batch=1, z_ground=zg, fb_max_px=fb_max_px)
    tracker.reset(frames[:1])
    for j in range(m):
        points, nframes = tracker.update(frames[j + 1:j + 2], motion=inputs[0, j][None])

    _, flows, ok, _, mid = track_geometry(points, nframes, m, dt)
    ok = ok[0]
    p_now = points[0, ok, :2]
    # the truth: whose footprint the ray of the point's last pixel meets (the camera's frame at frame m)
    g = back_project_to_ground(p_now, zg)[:, :2]
    cam = poses[m, 0]
    c, s = np.cos(cam[2]), np.sin(cam[2])
    world = cam[:2] + np.stack([c * g[:, 0] - s * g[:, 1], s * g[:, 0] + c * g[:, 1]], -1)
    d = np.linalg.norm(world[:, None] - poses[m, None, 1:, :2], axis=-1)        # (n, k)
    on = d < robot_radius
    labels = np.where(on.any(1), 1 + np.argmin(np.where(on, d, np.inf), 1), 0) if n_robots else np.zeros(len(d), int)
    robot_pixels = np.zeros((n_robots, 2))
    return FlowScene(pixels=mid[0, ok], flows=flows[0, ok], true_flows=np.zeros_like(flows[0, ok]),
                     labels=labels.astype(np.int64), follower_motion=np.stack([v_f, w_f], -1),
                     robot_pixels=robot_pixels, apparent_radius=np.zeros(n_robots), z_ground=zg)


def _scene_kwargs(scene: dict) -> dict:
    """The benchmark's scene block without the keys of the simulated scenes only (the noise is the tracker's)."""
    return {k: v for k, v in scene.items() if k not in ("flow_noise", "n_background", "points_per_robot", "occlude")}


def calibrate_flow_noise(scene: dict, seeds, quantile: float = NOISE_QUANTILE) -> float:
    """The tracker's flow noise [image units / s per component], measured on robot-free scenes of ``scene``.

    Every tracked point of such a scene is floor: eq. (14) is fitted to them
    (:func:`~omniform_env.perception.estimators.static_ground_consensus`), and the noise is
    the ``quantile`` of their squared residuals over the chi-square quantile of its
    2m degrees of freedom: the scale below which that share of the floor's tracks
    falls, tails included (the consensus's own least-quantile scale sees the core
    only, and image flow has heavier tails than Gaussian noise). ``seeds`` should
    differ from the scored scenes'. No ground truth is used.
    """
    kw = dict(_scene_kwargs(scene), n_robots=0)
    residuals, dof = [], None
    for seed in seeds:
        sc = image_flow_scene(seed, **kw)
        _, u, _ = static_ground_consensus(sc.pixels, sc.flows, sc.z_ground, rng=seed)
        H, _ = interaction_matrices(sc.pixels, sc.z_ground)
        residuals.append(((sc.flows - np.einsum("nmij,mj->nmi", H, u)) ** 2).sum((-1, -2)))
        dof = 2 * sc.flows.shape[1]
    r2 = np.concatenate(residuals)
    return float(np.sqrt(np.quantile(r2, quantile) / chi2_quantiles(quantile, np.array([dof]))[0]))


def image_segmentation_trials(methods, scene: dict, seeds, known_k: bool = False, noise_std=None,
                              scenes=None) -> dict:
    """:func:`~omniform_env.perception.synthetic.segmentation_trials` on :func:`image_flow_scene`'s scenes.

    ``scene``: keyword arguments of :func:`image_flow_scene` (the benchmark's
    ``flow_noise`` has no meaning here: the noise is what the tracker makes).
    ``noise_std``: the flow noise handed to every method (None: each estimates it
    from the scene; :func:`calibrate_flow_noise` measures the tracker's). ``scenes``:
    the scenes of ``seeds`` already made (one per seed), else they are made here.
    Returns ``{method: {"error", "error_max", "time_ms", "k_correct"}}`` plus
    ``"points"`` and ``"robot_points"`` (mean tracked points per scene, and on robots).
    """
    kw = _scene_kwargs(scene)
    seeds = list(seeds)
    scenes = [image_flow_scene(seed, **kw) for seed in seeds] if scenes is None else list(scenes)
    out = {m: {"error": [], "time_ms": [], "k_correct": []} for m in methods}
    for seed, sc in zip(seeds, scenes):
        W = flow_matrix(sc.flows)
        k_true = int(sc.labels.max()) + 1
        for m in methods:
            t0 = time.perf_counter()
            lab = segment_motions(W, k_true if known_k else None, method=m, pixels=sc.pixels, z_ground=sc.z_ground,
                                  rng=seed, noise_std=noise_std)
            out[m]["time_ms"].append(1e3 * (time.perf_counter() - t0))
            out[m]["error"].append(misclassification_rate(sc.labels, lab))
            out[m]["k_correct"].append(float(lab.max() + 1 == k_true))
    res = summarise_scores(out)
    res["points"] = float(np.mean([len(sc.labels) for sc in scenes]))
    res["robot_points"] = float(np.mean([int((sc.labels > 0).sum()) for sc in scenes]))
    return res
