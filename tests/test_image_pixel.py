"""The image_segmented mode's estimates: the followed robot's pixel (:class:`FollowedPixelFilter`) and the
calibrated flow noise."""

import importlib.util

import numpy as np
import pytest
from vision_fixtures import pipeline_stream

from omniform_env import FeedbackLinearizationPolicy, make
from omniform_env.env.layouts import SUMMARY_FIELDS
from omniform_env.perception.flow import (
    CALIBRATED_FLOW_NOISE_PX,
    FB_MAX_PX,
    MARKER_TIME_CONSTANT,
    PIXEL_TIME_CONSTANT,
    FollowedPixelFilter,
    calibrated_flow_noise,
)
from omniform_env.perception.tracker import VisionPipeline
from omniform_env.vision import SensorConfig

needs_cv2 = pytest.mark.skipif(importlib.util.find_spec("cv2") is None,
                               reason="needs OpenCV (the vision extra)")

DT = 0.05


def _rigid_group(steps, velocity, offsets, members):
    """A rigid group moving at ``velocity (2,)``: its true centre, the members' centroid and mean flow per step.

    ``offsets (N, 2)``: each track's fixed offset from the centre; ``members (steps, N)`` bool:
    which tracks the group holds at each step (its membership changes).
    """
    t = np.arange(steps) * DT
    centre = np.array([0.3, -0.2]) + t[:, None] * velocity
    w = members / members.sum(1, keepdims=True)
    centroid = centre + w @ offsets
    flow = np.broadcast_to(velocity, (steps, 2))          # every point of a rigid translating group moves alike
    return centre, centroid, flow


def test_propagated_pixel_matches_the_closed_form_when_the_membership_changes():
    # 6 tracks on a robot; at step 20 the three on its +x side drop out: the centroid jumps by delta
    offsets = np.array([[2, 1], [2, -1], [2, 0], [-2, 1], [-2, -1], [-2, 0]]) * 2e-3
    steps, jump = 60, 20
    members = np.ones((steps, 6), bool)
    members[jump:, :3] = False
    velocity = np.array([6e-3, -2e-3])
    centre, centroid, flow = _rigid_group(steps, velocity, offsets, members)
    f = FollowedPixelFilter("propagated", 512, DT, batch=1)
    out = np.array([f.update(centroid[i][None], flow[i][None], np.ones(1, bool))[0] for i in range(steps)])
    bias_before = offsets.mean(0)                            # the centroid's offset from the centre: 0
    bias_after = offsets[3:].mean(0)
    delta = bias_after - bias_before
    a = DT / PIXEL_TIME_CONSTANT
    k = np.arange(steps - jump) + 1
    # the propagation carries the motion exactly; the jump is let in as 1 - (1 - a)^k of itself after k steps
    expected = centre[jump:] + bias_before + delta * (1.0 - (1.0 - a) ** k)[:, None]
    np.testing.assert_allclose(out[:jump], centroid[:jump], atol=1e-12)
    np.testing.assert_allclose(out[jump:], expected, atol=1e-12)
    # one step after the jump the estimate moved by a tenth of it, where the centroid moved by all of it
    assert np.linalg.norm(out[jump] - centre[jump]) == pytest.approx(a * np.linalg.norm(delta), rel=1e-9)
    assert np.linalg.norm(centroid[jump] - centre[jump]) == pytest.approx(np.linalg.norm(delta), rel=1e-12)


def test_propagated_pixel_averages_alternating_members():
    # the group alternates between two halves with opposite offsets +-beta: closed form a beta / (2 - a)
    beta = np.array([3e-3, 1e-3])
    offsets = np.array([beta, -beta])
    steps = 400
    members = np.zeros((steps, 2), bool)
    members[::2, 0] = members[1::2, 1] = True
    centre, centroid, flow = _rigid_group(steps, np.array([-4e-3, 5e-3]), offsets, members)
    f = FollowedPixelFilter("propagated", 512, DT, batch=1)
    out = np.array([f.update(centroid[i][None], flow[i][None], np.ones(1, bool))[0] for i in range(steps)])
    a = DT / PIXEL_TIME_CONSTANT
    sign = np.where(np.arange(steps) % 2 == 0, 1.0, -1.0)[:, None]
    np.testing.assert_allclose((out - centre)[-20:], (sign * a * beta / (2.0 - a))[-20:], atol=1e-12)
    assert np.abs(out - centre)[-20:].max() < 0.06 * np.abs(beta).max()   # the centroid's error is beta


def test_filter_passes_the_pipeline_pixel_while_lost_and_restarts():
    f = FollowedPixelFilter("propagated", 512, DT, batch=2)
    z = np.array([[0.1, 0.2], [0.3, 0.4]])
    flow = np.array([[1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_array_equal(f.update(z, flow, np.array([True, True])), z)       # first: the centroid
    out = f.update(z, flow, np.array([True, False]))
    a = DT / PIXEL_TIME_CONSTANT
    np.testing.assert_allclose(out[0], z[0] + DT * flow[0] * (1 - a))                 # propagated, pulled back
    np.testing.assert_array_equal(out[1], z[1])                                       # lost: passed on
    z2 = z + 0.01
    out = f.update(z2, flow, np.array([True, True]))
    np.testing.assert_array_equal(out[1], z2[1])                                      # found again: restarts
    f.reset(np.array([True, False]))
    np.testing.assert_array_equal(f.update(z, flow, np.array([True, True]))[0], z[0])
    with pytest.raises(ValueError, match="pixel estimate"):
        FollowedPixelFilter("mean", 512, DT)


def test_centroid_estimate_is_the_pipeline_pixel():
    f = FollowedPixelFilter("centroid", 512, DT, batch=1)
    z = np.array([[0.25, -0.5]])
    for _ in range(3):
        np.testing.assert_array_equal(f.update(z, np.ones((1, 2)), np.ones(1, bool)), z)


@needs_cv2
def test_marker_centre_is_found_at_sub_pixel_precision():
    env = make("v_formation", obs_mode="image_segmented")
    env.reset(seed=0)
    images = env.batch.obs_model.last_images[0]
    truth = env.world.followed_pixel()[0]
    f = FollowedPixelFilter("marker", 512, DT, batch=2)
    px = 2.0 / 512
    for off in ([0.0, 0.0], [1.5, 0.0], [0.0, -1.5], [-1.0, 1.0]):
        err = np.linalg.norm(f.marker_centres(images, truth + np.array(off) * px) - truth, axis=-1) / px
        # measured: 0.14 and 0.58 px from every start (the group's centroid: about 1.2 px rms)
        assert err[0] < 0.3 and err[1] < 0.8, (off, err)
    edge = np.array([[0.999, 0.0], [0.0, -0.999]])                     # a window off the image: unchanged
    np.testing.assert_array_equal(f.marker_centres(images, edge), edge)

    # the pipeline's next search centre: while lost, the target's centre near its dead reckoning (within 2 px)
    f.update(truth, np.zeros((2, 2)), np.ones(2, bool), images)          # found: the filter holds the pixel
    near, far = truth + np.array([1.0, 0.0]) * px, truth + np.array([0.0, 4.0]) * px
    lost = np.zeros(2, bool)
    np.testing.assert_array_equal(f.search_centre(far, np.ones(2, bool), images), f.pixel)
    got = f.search_centre(near, lost, images)
    assert np.all(np.linalg.norm(got - truth, axis=-1) < 0.8 * px)
    moved = np.linalg.norm(f.search_centre(far, lost, images) - far, axis=-1)
    assert np.all(moved < 2.0 * px)                                      # never beyond the gate (MARKER_GATE_PX)
    centroid = FollowedPixelFilter("propagated", 512, DT, batch=2)
    np.testing.assert_array_equal(centroid.search_centre(near, lost, images), near)


@needs_cv2
@pytest.mark.slow
def test_marker_estimate_follows_the_true_pixel_closer_than_the_centroid():
    env = make("v_formation", obs_mode="image_segmented")                # default: image_pixel_estimate 2
    obs, _ = env.reset(seed=0)
    model = env.batch.obs_model
    assert model.pixel_filter.estimate == "marker"
    policy = FeedbackLinearizationPolicy(env)
    marker, centroid, used = [], [], []
    for step in range(260):
        obs, _, term, _, _ = env.step(policy(obs))
        assert not any(term.values())
        if step >= 200:                                                  # after the transient (t > 10 s)
            truth = env.world.followed_pixel()[0]
            o = np.stack(list(obs.values()))
            marker.append(np.linalg.norm(o[:, SUMMARY_FIELDS["pixel"]] - truth, axis=-1))
            centroid.append(np.linalg.norm(model.last_estimates["centroid"] - truth, axis=-1))
            used.append(model.pixel_filter.marker_used)
            # the pipeline's next search is centred on the filtered pixel where the robot is found
            ok = model.last_estimates["valid"]
            np.testing.assert_array_equal(model.pipeline.pred[ok], model.last_estimates["pixel"][ok])
    rms_marker, rms_centroid = (np.sqrt(np.mean(np.square(e))) for e in (marker, centroid))
    # measured on steps 200-260: marker 2.7e-3, the group's centroid on the same steps 6.5e-3, the target used on 88 %
    assert rms_marker < 4e-3, rms_marker
    assert rms_marker < 0.6 * rms_centroid, (rms_marker, rms_centroid)
    assert np.mean(used) > 0.7
    assert MARKER_TIME_CONSTANT < PIXEL_TIME_CONSTANT


def test_pixel_estimate_key_is_validated():
    with pytest.raises(ValueError, match="sensor.image_pixel_estimate"):
        make("v_formation", obs_mode="image_segmented", sensor={"image_pixel_estimate": 3})


def test_pipeline_hands_the_given_noise_to_the_consensus():
    stream, sc = pipeline_stream(1, 12)
    cfg = SensorConfig.from_dict({})
    shares = {}
    for noise in (None, 0.004, 0.04):
        pipe = VisionPipeline(sc.z_ground, sc.dt, cfg, batch=2, rng=5, noise_std=noise)
        for step in stream:
            pipe.update(*step)
        if noise is not None:
            # tau^2 = chi2(2m) sigma^2: the noise behind the threshold is the given one, in every camera
            np.testing.assert_allclose(pipe.noise_var, noise ** 2, rtol=1e-12)
        else:
            assert not np.allclose(pipe.noise_var, 0.004 ** 2, rtol=0.05)
        shares[noise] = pipe.inlier_share.copy()
    assert np.all(shares[0.04] >= shares[0.004])                    # a wider threshold explains more points
    with pytest.raises(ValueError, match="noise_std must be > 0"):
        VisionPipeline(sc.z_ground, sc.dt, cfg, noise_std=0.0)
    with pytest.raises(ValueError, match="compiled pipeline"):
        VisionPipeline(sc.z_ground, sc.dt, cfg, noise_std=0.004, compiled=True)


def test_calibrated_flow_noise_scales_with_the_pixel():
    assert calibrated_flow_noise(512, 0.05) == pytest.approx(CALIBRATED_FLOW_NOISE_PX * (2 / 512) / 0.05)
    assert calibrated_flow_noise(1024, 0.05) == pytest.approx(0.5 * calibrated_flow_noise(512, 0.05))


@needs_cv2
def test_image_segmented_hands_its_pipeline_the_calibrated_noise():
    env = make("v_formation", obs_mode="image_segmented", sensor={"flow_image_size": 64})
    assert env.batch.obs_model.pipeline.noise_std == pytest.approx(calibrated_flow_noise(64, 0.05))
    env = make("v_formation", obs_mode="image_segmented", sensor={"flow_image_size": 64, "image_flow_noise": 0})
    assert env.batch.obs_model.pipeline.noise_std is None
    assert env.batch.obs_model.pipeline.compiled == env.world.backend.compiled    # without the noise: the default
    env = make("v_formation", obs_mode="image_segmented", sensor={"flow_image_size": 64, "compiled_pipeline": 1})
    assert not env.batch.obs_model.pipeline.compiled          # the calibrated noise is the NumPy pipeline's


@needs_cv2
def test_calibrated_flow_noise_is_what_the_calibration_measures():
    # the constant's measurement, redone: robot-free scenes at 512 px, the tracker's default threshold
    from omniform_env.perception.image_scenes import calibrate_flow_noise

    measured = calibrate_flow_noise(dict(size=512, fb_max_px=FB_MAX_PX, r_min=0.1, r_max=0.9), range(1000, 1005))
    assert measured == pytest.approx(calibrated_flow_noise(512, 0.05), rel=0.03)
