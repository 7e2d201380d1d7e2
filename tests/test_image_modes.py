"""The image observation modes: ``image`` (pixels + header) and ``image_segmented`` (the pipeline on image flow)."""

import importlib.util
import sys

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from omniform_env import FeedbackLinearizationPolicy, FormationBatch, make
from omniform_env.env.layouts import HEADER_FIELDS, SUMMARY_FIELDS
from omniform_env.extras import MissingExtra

needs_cv2 = pytest.mark.skipif(importlib.util.find_spec("cv2") is None,
                               reason="needs OpenCV (the vision extra)")

SMALL = {"image_size": 32}
LIMITS = {"actuators": {"limits": True, "v_max": 1.5, "omega_max": 1.5}}


@pytest.mark.parametrize("sensor", [SMALL, dict(SMALL, image_header=0, image_frames=1)])
def test_image_mode_passes_the_parallel_api_test(sensor):
    parallel_api_test(make("v_formation", obs_mode="image", sensor=sensor), num_cycles=40)


@needs_cv2
def test_image_segmented_passes_the_parallel_api_test():
    parallel_api_test(make("v_formation", obs_mode="image_segmented", sensor={"flow_image_size": 128}, **LIMITS),
                      num_cycles=12)


def test_image_observation_layout_and_frames():
    env = make("v_formation", obs_mode="image", sensor=SMALL)
    space = env.observation_space("follower_0")
    assert isinstance(space, gymnasium.spaces.Dict)
    assert space["image"].shape == (2, 32, 32) and space["image"].dtype == np.uint8
    obs, _ = env.reset(seed=0)
    first = obs["follower_0"]
    assert first in space
    np.testing.assert_array_equal(first["image"][0], first["image"][1])      # no previous frame yet
    assert first["header"][HEADER_FIELDS["cue_valid"]][0] == 1.0 and first["header"][HEADER_FIELDS["frames"]][0] == 0
    policy = {a: np.array([1.0, 0.5], np.float32) for a in env.agents}
    obs, *_ = env.step(policy)
    second = obs["follower_0"]
    np.testing.assert_array_equal(second["image"][1], first["image"][0])     # channel 1: the previous frame
    assert np.mean(second["image"][0] != first["image"][0]) > 0.1
    assert second["header"][HEADER_FIELDS["cue_valid"]][0] == 0.0 and second["header"][HEADER_FIELDS["frames"]][0] == 1
    np.testing.assert_allclose(second["header"][HEADER_FIELDS["last_command"]], [2.0, 1.0])
    r = np.sqrt((np.stack(np.meshgrid(np.arange(32), np.arange(32)), -1) - 15.5) ** 2).sum(-1) ** 0.5
    assert np.all(second["image"][0][r > 16.5] == 0)                          # dark beyond the horizon


def test_image_mode_masked_reset_keeps_the_other_worlds_previous_frame():
    b = FormationBatch("v_formation", 2, "image", sensor=SMALL)
    b.reset(seed=0)
    o1 = b.step(np.ones((2, 2, 2)))[0]
    o2 = b.reset(mask=np.array([True, False]))
    np.testing.assert_array_equal(o2["image"][1], o1["image"][1])            # world 1 did not move
    np.testing.assert_array_equal(o2["image"][0, :, 0], o2["image"][0, :, 1])
    o3 = b.step(np.ones((2, 2, 2)))[0]
    np.testing.assert_array_equal(o3["image"][1, :, 1], o1["image"][1, :, 0])


@needs_cv2
def test_image_modes_in_the_gymnasium_views():
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    for sensor, kind in ((SMALL, gymnasium.spaces.Dict), (dict(SMALL, image_header=0), gymnasium.spaces.Box)):
        env = gymnasium.make("omniform_env/VFormation-v0", view="centralised", obs_mode="image", sensor=sensor,
                             render_mode="rgb_array")
        assert isinstance(env.observation_space, kind)
        gym_check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)
        env.reset(seed=0)
        frame = env.render()
        assert frame.ndim == 3 and frame.shape[-1] == 3 and frame.dtype == np.uint8
    image = env.observation_space
    assert image.shape == (4, 32, 32)                                       # two followers x two frames
    with pytest.raises(ValueError, match="single-follower view"):
        gymnasium.make("omniform_env/VFormation-v0", view="single_follower", obs_mode="image")


@pytest.mark.slow
def test_views_record_video(tmp_path):
    pytest.importorskip("moviepy", reason="RecordVideo writes through moviepy")
    env = gymnasium.make("omniform_env/VFormation-v0", view="centralised", render_mode="rgb_array", duration=0.5)
    env = gymnasium.wrappers.RecordVideo(env, str(tmp_path), episode_trigger=lambda e: True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        done = term or trunc
    env.close()
    assert list(tmp_path.glob("*.mp4"))


@needs_cv2
@pytest.mark.slow
def test_image_segmented_estimates_follow_the_truth():
    env = make("v_formation", obs_mode="image_segmented", **LIMITS)
    obs, _ = env.reset(seed=0)
    policy = FeedbackLinearizationPolicy(env)
    errors, valid, own = [], [], []
    for _ in range(40):
        obs, _, term, _, infos = env.step(policy(obs))
        assert not any(term.values())
        o = np.stack(list(obs.values()))
        assert np.all(np.isfinite(o))
        errors.append(np.linalg.norm(o[:, SUMMARY_FIELDS["pixel"]] - env.world.followed_pixel()[0], axis=-1))
        valid.append(o[:, SUMMARY_FIELDS["valid"]][:, 0])
        own.append(np.abs(o[:, SUMMARY_FIELDS["own_motion"]] - env.world.follower_inputs()[0]).max())
    # measured: pixel within about 0.005, valid 90 %, own motion within 0.02 of the command
    assert np.median(errors) < 0.02
    assert np.mean(valid) > 0.6
    assert np.median(own) < 0.05


@needs_cv2
def test_an_image_segmented_world_sees_the_same_in_any_batch():
    """World 1 of a batch of two (seed 0) and a batch of one seeded 1 see the same, bit for bit.

    Each camera's images go to OpenCV alone. A mosaic of every camera's images (what the
    tracker did before) gave other tracks: the corner threshold was the whole mosaic's,
    and a point's float32 coordinates in a tall image round differently (up to 9e-3 in
    the summary at 512 pixels).
    """
    sensor = {"flow_image_size": 128}
    two, one = FormationBatch("v_formation", 2, "image_segmented", sensor=sensor), \
        FormationBatch("v_formation", 1, "image_segmented", sensor=sensor)
    np.testing.assert_array_equal(two.reset(seed=0)[1:], one.reset(seed=1))
    rng = np.random.default_rng(0)
    for t in range(10):
        actions = rng.uniform(-1.0, 1.0, (2, 2, 2)) * np.array([0.3, 0.2])
        last = one.step(actions[1:])[0]
        np.testing.assert_array_equal(two.step(actions)[0][1:], last)
        if t == 5:                                        # world 0 reset: world 1 keeps what it saw
            np.testing.assert_array_equal(two.reset(mask=np.array([True, False]))[1:], last)


@needs_cv2
@pytest.mark.parametrize("size", [16, 24])
def test_image_segmented_runs_on_the_smallest_images(size):
    # at 16 px the annulus less a Lucas-Kanade window leaves no pixel to seek corners in (every ring
    # empty): nothing is tracked; at 24 px some rings are empty; never NaN, the followed robot not found
    b = FormationBatch("v_formation", 2, "image_segmented", sensor={"flow_image_size": size})
    assert (max if size == 16 else min)(r.size for r in b.obs_model.flow._rings) == 0
    obs = b.reset(seed=0)
    for _ in range(3):
        obs = b.step(np.zeros((2, 2, 2)))[0]
    assert np.all(np.isfinite(obs)) and np.all(obs[..., SUMMARY_FIELDS["valid"]] == 0.0)
    assert b.obs_model.flow.run.any() == (size == 24)


def test_image_segmented_needs_the_vision_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(MissingExtra, match=r"omniform_env\[vision\]"):
        make("v_formation", obs_mode="image_segmented")
    make("v_formation", obs_mode="image", sensor=SMALL)                      # NumPy only


def test_image_sensor_keys_are_validated():
    for bad, match in (({"image_size": 8}, "image_size"), ({"image_frames": 3}, "image_frames"),
                       ({"image_header": 2}, "image_header"), ({"flow_image_size": 0}, "flow_image_size")):
        with pytest.raises(ValueError, match=match):
            make("v_formation", obs_mode="image", sensor=bad)


def test_images_doc_cites_tests_and_results_that_exist():
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = (root / "docs" / "images.md").read_text()
    for file, name in re.findall(r"tests/(test_\w+\.py)::(\w+)", text):
        assert f"def {name}(" in (root / "tests" / file).read_text(), f"docs/images.md cites missing {file}::{name}"
    for path in re.findall(r"`((?:docs|omniform_env|configs|tests|baselines)/[\w/.]+)`", text):
        assert (root / path).exists(), f"docs/images.md cites missing {path}"


@pytest.mark.parametrize("header, policy", [(1, "MultiInputPolicy"), (0, "CnnPolicy")])
def test_parameter_sharing_ppo_on_images_through_sb3vecenv(tmp_path, header, policy):
    # the project's own VecEnv (W worlds x F followers) carries uint8 images and the Dict with its header
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from omniform_env.rl import SB3VecEnv
    from omniform_env.rl.checkpoints import check_observation_size

    venv = SB3VecEnv("random_leader", 2, obs_mode="image", sensor={"image_size": 36, "image_header": header},
                     duration=1.0)
    obs = venv.reset(seed=0)
    image = obs["image"] if header else obs
    assert image.dtype == np.uint8 and image.shape == (4, 2, 36, 36) and image.max() > 0
    ended = []
    for _ in range(12):                                             # past the 10-step episode: terminal obs
        obs, _, done, infos = venv.step(np.zeros((4, 2), np.float32))
        ended += [i for i in infos if "terminal_observation" in i]
    assert len(ended) == 4
    assert venv.observation_space.contains(ended[0]["terminal_observation"])
    model = PPO(policy, venv, n_steps=8, batch_size=16, n_epochs=1, seed=0,
                policy_kwargs={"net_arch": [16], "normalize_images": True})
    model.learn(32)
    assert model.num_timesteps >= 32
    ck = type("Ck", (), {"model": model, "config": {"obs_mode": "image"}, "kind": "ppo", "folder": tmp_path,
                         "normalizer": None})()
    check_observation_size(ck, venv.observation_space, "the same env")          # the trained layout passes
    other = SB3VecEnv("random_leader", 1, obs_mode="image", sensor={"image_size": 40, "image_header": header})
    with pytest.raises(ValueError, match=r"trained on obs_mode 'image' observations of .*36, 36\) uint8.*40, 40"):
        check_observation_size(ck, other.observation_space, "another env")
