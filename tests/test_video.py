"""Videos of rollouts: evaluate --video (MP4 or GIF) and the writer's errors."""

import sys

import numpy as np
import pytest

from omniform_env import make
from omniform_env.cli.evaluate import main as evaluate_main
from omniform_env.evaluation import record_episode, write_video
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


def test_record_episode_needs_rgb_array_and_frames(tmp_path, monkeypatch):
    env = make("v_formation")
    with pytest.raises(ValueError, match="rgb_array"):
        record_episode(env, lambda obs: {a: np.zeros(2) for a in obs}, 0, tmp_path / "x.mp4")
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "x.gif", [], 10)
    monkeypatch.setitem(sys.modules, "imageio", None)
    with pytest.raises(MissingExtra, match=r"omniform_env\[video\]"):
        write_video(tmp_path / "x.gif", [np.zeros((4, 4, 3), np.uint8)], 10)
