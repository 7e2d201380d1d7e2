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

from types import SimpleNamespace

import numpy as np

from ..geometry.camera import back_project_to_ground
from ..geometry.kinematics import integrate_unicycle
from ..vision.config import SensorConfig
from ..vision.render import ImageRenderer
from .flow import ImageFlowTracker
from .segmentation import flow_matrix
from .synthetic import FlowScene, place_robots, score_methods, summarise_scores
from .tracker import track_geometry

__all__ = ["image_flow_scene", "image_segmentation_trials"]


def image_flow_scene(rng=None, *, n_robots: int = 2, robot_radius: float = 0.25, num_frames: int = 5,
                     z_ground: float = -1.0, r_min: float = 0.2, r_max: float = 0.9, follower_speed: float = 0.5,
                     robot_speed: tuple = (0.2, 0.8), robot_distance: tuple = (1.5, 4.0), turn_rate: float = 0.3,
                     velocity_jitter: float = 0.25, size: int = 512, dt: float = 0.05,
                     max_features: int = 256) -> FlowScene:
    """One rendered scene: tracked points, their measured flows over ``num_frames`` frames, true labels.

    Scene parameters as :func:`~omniform_env.perception.synthetic.synthetic_flow_scene`;
    ``size``: image side [pixels]; ``dt``: seconds per frame. The robots are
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
    renderer = ImageRenderer(scene, [0], size, body_height=0.0, interpolation="bilinear", supersample=4)
    frames = renderer.render(poses)[:, 0]                                       # (m + 1, S, S)
    config = SensorConfig.from_dict({"window": m, "max_features": max_features})
    tracker = ImageFlowTracker(config, size, dt, r_min, r_max, batch=1, z_ground=zg)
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
    labels = np.where(on.any(1), 1 + np.argmin(np.where(on, d, np.inf), 1), 0)
    robot_pixels = np.zeros((n_robots, 2))
    return FlowScene(pixels=mid[0, ok], flows=flows[0, ok], true_flows=np.zeros_like(flows[0, ok]),
                     labels=labels.astype(np.int64), follower_motion=np.stack([v_f, w_f], -1),
                     robot_pixels=robot_pixels, apparent_radius=np.zeros(n_robots), z_ground=zg)


def image_segmentation_trials(methods, scene: dict, seeds, known_k: bool = False) -> dict:
    """:func:`~omniform_env.perception.synthetic.segmentation_trials` on :func:`image_flow_scene`'s scenes.

    ``scene``: keyword arguments of :func:`image_flow_scene` (the benchmark's
    ``flow_noise`` has no meaning here: the noise is what the tracker makes).
    Returns ``{method: {"error", "error_max", "time_ms", "k_correct"}}`` plus
    ``"points"`` and ``"robot_points"`` (mean tracked points per scene, and on robots).
    """
    scene = {k: v for k, v in scene.items() if k not in ("flow_noise", "n_background", "points_per_robot",
                                                         "occlude")}
    out = {m: {"error": [], "time_ms": [], "k_correct": []} for m in methods}
    points, robot_points = [], []
    for seed in seeds:
        sc = image_flow_scene(seed, **scene)
        points.append(len(sc.labels))
        robot_points.append(int((sc.labels > 0).sum()))
        score_methods(out, flow_matrix(sc.flows), sc.labels, sc.pixels, sc.z_ground, methods, known_k, seed)
    res = summarise_scores(out)
    res["points"] = float(np.mean(points))
    res["robot_points"] = float(np.mean(robot_points))
    return res
