"""Optical flow from the rendered images (omniform_env/perception/flow.py) against eq. (2)."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from omniform_env.extras import MissingExtra
from omniform_env.geometry.camera import ground_depth, planar_flow
from omniform_env.perception.flow import ImageFlowTracker
from omniform_env.sim.scenario import load_scenario
from omniform_env.vision.config import SensorConfig
from omniform_env.vision.render import ImageRenderer

needs_cv2 = pytest.mark.skipif(importlib.util.find_spec("cv2") is None,
                               reason="needs OpenCV (the vision extra)")

SC = load_scenario("v_formation")
DT = 0.05
CFG = SensorConfig.from_dict({})
FAR = 1e4


def camera_path(v, omega, start=(1.0, 2.0, 0.3)):
    """The camera's pose at time t driving at (v, omega) from ``start`` (an exact unicycle arc)."""
    x0, y0, th0 = start

    def pose(t):
        if omega == 0.0:
            return (x0 + v * t * np.cos(th0), y0 + v * t * np.sin(th0), th0)
        th = th0 + omega * t
        return (x0 + v / omega * (np.sin(th) - np.sin(th0)), y0 - v / omega * (np.cos(th) - np.cos(th0)), th)
    return pose


def tracked_flows(size, interpolation, v, omega, steps=6):
    rend = ImageRenderer(SC, [1, 2], size, interpolation=interpolation)
    pose = camera_path(v, omega)

    def image(t):
        p = np.array([[FAR, FAR, 0.0], pose(t), [-FAR, FAR, 0.0]])[None]
        return rend.render(p)[:, 0]

    trk = ImageFlowTracker(CFG, size, DT, SC.r_min, SC.r_max, batch=1)
    trk.reset(image(0.0))
    for s in range(1, steps + 1):
        pts, frames = trk.update(image(s * DT))
    return pts[0], frames[0]


def analytic_error(pts, v, omega):
    """|measured - eq. (2)| of the newest flow of every usable track, and the analytic flows' median size."""
    ok = pts[:, -1] > 0.5
    p, fl = pts[ok, :2], pts[ok, 2:2 + 2 * CFG.window].reshape(-1, CFG.window, 2)
    mid = p - 0.5 * DT * fl[:, -1]                                            # the step's midpoint
    lam = ground_depth(mid, SC.z_ground)
    # a static point relative to a camera driving at (v, omega): V = (-v, 0, 0), Omega = (0, 0, -omega)
    true = planar_flow(mid, lam, -omega, np.stack([np.full(len(mid), -v), np.zeros(len(mid))], -1))
    return np.linalg.norm(fl[:, -1] - true, axis=-1), np.median(np.linalg.norm(true, axis=-1))


@needs_cv2
@pytest.mark.parametrize("v, omega", [(0.5, 0.0), (0.0, 0.3), (1.0, 0.5)])
def test_image_flow_matches_eq2_for_ego_motion(v, omega):
    pts, frames = tracked_flows(512, "bilinear", v, omega)
    assert frames == CFG.window
    err, typical = analytic_error(pts, v, omega)
    assert len(err) >= 0.9 * CFG.max_features                                # the slots stay filled
    # measured on this renderer: median 0.0035 (pure motions), 0.006 (both); about 0.07 px per frame at 512 px
    assert np.median(err) < 0.008
    assert np.median(err) < 0.1 * typical
    assert np.percentile(err, 90) < 0.02


@needs_cv2
def test_image_flow_at_128_pixels_numpy_floor():
    pts, _ = tracked_flows(128, "nearest", 0.5, 0.0)
    err, typical = analytic_error(pts, 0.5, 0.0)
    # measured 0.023 (0.012 without the 5-px refinement, which is sized for the 512-px images)
    assert np.median(err) < 0.035 and np.median(err) < 0.25 * typical


@needs_cv2
def test_tracker_layout_rows_and_errors():
    rend = ImageRenderer(SC, [1, 2], 64)
    poses = np.array([[[FAR, FAR, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 0.0]]] * 2)
    trk = ImageFlowTracker(CFG, 64, DT, SC.r_min, SC.r_max, batch=4)
    imgs = rend.render(poses).reshape(4, 64, 64)
    trk.reset(imgs)
    pts, frames = trk.points(), trk.frames
    assert pts.shape == (4, CFG.max_features, 2 + 2 * CFG.window + 1)
    assert np.all(frames == 0) and np.all(pts[..., 2:-1] == 0.0)
    assert np.all(pts[..., -1].sum(1) > 20)                                    # corners found in every image
    poses[:, 1, 0] += 0.02
    imgs2 = rend.render(poses).reshape(4, 64, 64)
    pts2, frames2 = trk.update(imgs2, rows=np.array([True, False, True, False]))
    assert frames2.tolist() == [1, 0, 1, 0]
    np.testing.assert_array_equal(pts2[1], pts[1])                            # not stepped: unchanged
    with pytest.raises(ValueError, match="images must be uint8"):
        trk.update(imgs2[:2])


def test_missing_opencv_names_the_vision_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(MissingExtra, match=r"omniform_env\[vision\]"):
        ImageFlowTracker(CFG, 64, DT, SC.r_min, SC.r_max)
    with pytest.raises(MissingExtra, match=r"omniform_env\[vision\]"):
        ImageRenderer(SC, [1, 2], 64, interpolation="bilinear")
    ImageRenderer(SC, [1, 2], 64)                                              # NumPy alone: no extra needed


@needs_cv2
def test_forward_backward_threshold_is_validated():
    with pytest.raises(ValueError, match="fb_max_px"):
        ImageFlowTracker(CFG, 64, DT, SC.r_min, SC.r_max, fb_max_px=0.0)
    assert ImageFlowTracker(CFG, 64, DT, SC.r_min, SC.r_max, fb_max_px=0.3).fb_max_px == 0.3


@needs_cv2
def test_image_scene_segments_with_the_calibrated_noise():
    from omniform_env.perception.image_scenes import calibrate_flow_noise, image_flow_scene
    from omniform_env.perception.segmentation import flow_matrix, misclassification_rate, segment_motions
    scene = {"num_frames": 5, "n_robots": 2, "robot_radius": 0.25, "flow_noise": 0.005}
    sc = image_flow_scene(0, **{k: v for k, v in scene.items() if k != "flow_noise"})
    assert (sc.labels == 1).sum() >= 5 and (sc.labels == 2).sum() >= 5         # the textured robots are tracked
    noise = calibrate_flow_noise(dict(scene, size=256), [1000])
    assert 0.001 < noise < 0.02                                                  # image units / s at 256 px
    # the tracker's noise at 1024 px (docs/results/segmentation_images: 0.00224) separates the scene's three motions
    lab = segment_motions(flow_matrix(sc.flows), None, method="ego_consensus", pixels=sc.pixels, z_ground=sc.z_ground,
                          rng=0, noise_std=0.00224)
    assert misclassification_rate(sc.labels, lab) < 0.02


@needs_cv2
def test_image_segmentation_benchmark_script_runs(tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from baseline_scripts import load_baseline
    res = load_baseline("image_segmentation_benchmark").main(
        ["--out", str(tmp_path), "--seeds", "1", "--calibration-seeds", "1", "--size", "192"])
    assert (tmp_path / "results.json").exists() and "noise calibrated" in (tmp_path / "table.md").read_text()
    assert res["calibrated_noise_std"] > 0 and res["base"]["points"] > 20
    assert set(res) >= {"base", "base_known_k", "calibrated", "calibrated_known_k"}
