"""Videos of rollouts: evaluate --video (MP4 or GIF) and the writer's errors."""

import sys

import numpy as np
import pytest

from omniform_env import make
from omniform_env.cli.evaluate import main as evaluate_main
from omniform_env.env.rendering import RasterRenderer
from omniform_env.evaluation import RolloutRecorder, record_episode, write_video
from omniform_env.extras import MissingExtra

pytest.importorskip("imageio")


def test_evaluate_writes_a_video(tmp_path, name="rollout.mp4"):
    evaluate_main(["--seeds", "1", "--no-plots", "--out", str(tmp_path), "--video", str(tmp_path / name),
                   "--video-every", "5", "--set", "duration=0.5"])
    written = list(tmp_path.glob("rollout.*"))
    assert len(written) == 1 and written[0].stat().st_size > 1000
    import imageio.v3 as iio

    frames = iio.imread(written[0])
    assert frames.ndim == 4 and frames.shape[0] >= 2 and frames.shape[-1] == 3


def test_write_video_gif(tmp_path):
    import imageio.v3 as iio

    frames = [np.full((8, 8, 3), 40 * i, np.uint8) for i in range(3)]
    path = write_video(tmp_path / "x.gif", frames, 10)
    assert path.suffix == ".gif" and iio.imread(path).shape[0] == 3


def test_a_video_needs_frames_and_the_video_extra(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "x.gif", [], 10)
    monkeypatch.setitem(sys.modules, "imageio", None)
    with pytest.raises(MissingExtra, match=r"omniform_env\[video\]"):
        write_video(tmp_path / "x.gif", [np.zeros((4, 4, 3), np.uint8)], 10)


def test_record_episode_runs_on_any_env_and_keeps_every_nth_frame(tmp_path):
    env = make("v_formation", duration=1.0)                       # 20 steps; no render_mode needed
    path = record_episode(env, lambda obs: {a: np.zeros(2) for a in obs}, 0, tmp_path / "x.gif", every=5)
    import imageio.v3 as iio

    assert iio.imread(path).shape[0] == 5                          # the reset, steps 5, 10, 15 and the last
    with pytest.raises(ValueError, match="every"):
        RolloutRecorder(0)


def test_evaluate_video_goes_under_out_and_needs_no_matplotlib(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(sys.modules, "matplotlib", None)             # frames are drawn with NumPy
    evaluate_main(["--seeds", "2", "--no-plots", "--out", "run", "--video", "--set", "duration=1.0"])
    assert (tmp_path / "run" / "rollout.mp4").stat().st_size > 1000 and not list(tmp_path.glob("*.mp4"))
    evaluate_main(["--seeds", "1", "--no-plots", "--out", "run", "--overwrite", "--video", "sub/roll.gif",
                   "--set", "duration=1.0"])
    assert (tmp_path / "run" / "sub" / "roll.gif").is_file()


def test_raster_frame_shows_the_robots_and_the_insets():
    env = make("v_formation")
    env.reset(seed=0)
    renderer = RasterRenderer(env.scenario, size=(720, 480))
    world = env.world
    frame = renderer.draw(world, world.poses[:1].copy(), world.followed_pixel()[0])
    assert frame.shape == (480, 720, 3) and frame.dtype == np.uint8
    P, poses = renderer.panel, world.poses[0]
    centre = poses[:, :2].mean(axis=0)
    scale = P / (2 * max(4.0, 1.3 * np.ptp(poses[:, :2], axis=0).max()))
    row, col = (int(P / 2 - (poses[0, 1] - centre[1]) * scale), int(P / 2 + (poses[0, 0] - centre[0]) * scale))
    assert tuple(frame[row, col]) == (214, 39, 40)                  # the leader, red, at its position
    q, left = renderer.inset, P + 6
    d = world.desired[0]                                            # the desired pixel: a black x in inset 0
    r, c = int(round(4 + (1 - d[1]) * q / 2)), int(round(left + (d[0] + 1) * q / 2))
    assert tuple(frame[r, c]) == (0, 0, 0)
    assert tuple(frame[4 + q // 2, left + q // 2]) == (205, 205, 205)   # the blind disk at the centre
    with pytest.raises(ValueError, match="at least"):
        RasterRenderer(env.scenario, size=(100, 40))
