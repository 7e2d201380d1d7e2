"""A rollout as a video: frames drawn with NumPy, written to an MP4 or a GIF (``video`` extra).

The frames are :class:`~omniform_env.env.rendering.RasterRenderer`'s (no matplotlib, a
few milliseconds each): the top-down view with every follower's camera image as an inset
(and, in ``image_segmented``, its tracked points coloured by segment). A
:class:`RolloutRecorder` draws them during an episode the harness runs anyway
(:func:`~omniform_env.evaluation.harness.evaluate`'s ``on_step``), so a video costs its
frames, not an extra episode.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..checks import check_integer
from ..env.layouts import SUMMARY_FIELDS
from ..env.rendering import RasterRenderer
from ..extras import require

__all__ = ["RolloutRecorder", "record_episode", "write_video"]


_X264 = {"macro_block_size": 1, "quality": None, "ffmpeg_params": ["-preset", "ultrafast", "-crf", "28"]}
"""imageio-ffmpeg settings: x264's ultrafast preset, ~5 ms a frame (its default takes ~35, longer than the episode)."""


class RolloutRecorder:
    """A harness ``on_step`` hook that draws every ``every``-th step of one episode (and its last).

    With ``path`` an ``.mp4``, each frame goes to ffmpeg as it is drawn (ffmpeg encodes in its own
    process while the episode runs on); otherwise, or without ffmpeg, the frames are kept in
    :attr:`frames` and written by :meth:`write`. :attr:`fps` is real time, ``1 / (every * dt)``;
    ``size``: ``(width, height)`` of a frame.
    """

    def __init__(self, every: int = 10, size=(720, 480), path: str | Path | None = None):
        self.every = check_integer(every, "every", low=1)
        self.size = size
        self.path = None if path is None else Path(path)
        if self.path is not None:
            require("imageio", "video")                         # before the episode, not after it
        self.frames: list[np.ndarray] = []
        self.fps: float | None = None
        self._renderer = None
        self._writer = None
        self._trail: list[np.ndarray] = []
        self._step = 0

    def __call__(self, env, observations: dict) -> None:
        world = env.world
        if self._renderer is None or self._renderer.scenario is not env.scenario:
            self._renderer = RasterRenderer(env.scenario, self.size)
            self.fps = 1.0 / (self.every * env.scenario.dt)
        if not self._trail or float(world.time[0]) == 0.0:      # a reset: a new trail
            self._trail, self._step = [], 0
        self._trail.append(world.poses[0].copy())
        if self._step % self.every == 0 or not env.agents:
            measured = None
            if env.batch.obs_model.summary_layout:
                measured = np.full((len(env.possible_agents), 2), np.nan)
                for i, a in enumerate(env.possible_agents):
                    if a in observations:
                        measured[i] = observations[a][SUMMARY_FIELDS["pixel"]]
            self._emit(self._renderer.draw(world, np.asarray(self._trail), world.followed_pixel()[0],
                                           measured, obs_model=env.batch.obs_model))
        self._step += 1

    def _emit(self, frame: np.ndarray) -> None:
        if self._writer is None and not self.frames and self.path is not None and self.path.suffix.lower() == ".mp4":
            try:
                require("imageio_ffmpeg", "video")
                import imageio

                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._writer = imageio.get_writer(self.path, fps=self.fps, **_X264)
            except ImportError:
                pass                                            # no ffmpeg: a GIF at the end (write_video)
        if self._writer is not None:
            self._writer.append_data(frame)
        else:
            self.frames.append(frame)

    def write(self, path: str | Path | None = None) -> Path:
        """Finish the video: close the stream to ``path``, or write the kept frames (to ``path`` if given)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            return self.path
        target = path if path is not None else self.path
        if target is None:
            raise ValueError("write needs a path: this recorder was built without one")
        return write_video(target, self.frames, self.fps or 1.0)


def write_video(path: str | Path, frames: list[np.ndarray], fps: float) -> Path:
    """Write ``frames`` (each ``(H, W, 3)`` uint8) to ``path``: MP4 through imageio-ffmpeg, GIF for ``.gif``.

    An ``.mp4`` path falls back to a GIF beside it (same name, ``.gif``) when ffmpeg
    is missing. Returns the path written.
    """
    imageio = require("imageio", "video")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not frames:
        raise ValueError("no frames to write")
    if path.suffix.lower() != ".gif":
        try:
            require("imageio_ffmpeg", "video")
            imageio.mimwrite(path, frames, fps=fps, **_X264)
            return path
        except ImportError:
            path = path.with_suffix(".gif")
    imageio.mimwrite(path, frames, duration=1000.0 / fps, loop=0)
    return path


def record_episode(env, policy: Callable, seed: int, path: str | Path, every: int = 10,
                   fps: float | None = None) -> Path:
    """Run one episode of ``env`` (a PettingZoo :class:`~omniform_env.env.parallel.FormationEnv`) and write its video.

    ``policy``: as the harness takes it (dict of observations -> dict of actions); every
    ``every``-th frame is kept. ``fps``: of the video (default: real time, ``1 / (every * dt)``).
    Returns the path written.
    """
    from .harness import run_episode

    recorder = RolloutRecorder(every)
    run_episode(env, policy, seed, on_step=recorder)
    return write_video(path, recorder.frames, recorder.fps if fps is None else float(fps))
