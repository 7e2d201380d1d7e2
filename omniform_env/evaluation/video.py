"""A rollout as a video: the environment's ``rgb_array`` frames written to an MP4 or a GIF (``video`` extra).

The frames are :class:`~omniform_env.env.rendering.FormationRenderer`'s: the top-down
view with every follower's camera image as an inset (and, in ``image_segmented``,
its tracked flows coloured by segment).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..checks import check_integer
from ..extras import require

__all__ = ["record_episode", "write_video"]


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
            imageio.mimwrite(path, frames, fps=fps, macro_block_size=1)
            return path
        except ImportError:
            path = path.with_suffix(".gif")
    imageio.mimwrite(path, frames, duration=1000.0 / fps, loop=0)
    return path


def record_episode(env, policy: Callable, seed: int, path: str | Path, every: int = 10,
                   fps: float | None = None) -> Path:
    """Run one episode of ``env`` (a PettingZoo env built with ``render_mode="rgb_array"``) and write every ``every``-th frame.

    ``policy``: as the harness takes it (dict of observations -> dict of actions).
    ``fps``: of the video (default: real time, ``1 / (every * dt)``). Returns the path written.
    """
    every = check_integer(every, "every", low=1)
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("record_episode needs an env built with render_mode='rgb_array'")
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    frames = [env.render()]
    step = 0
    while env.agents:
        obs, *_ = env.step(policy({a: obs[a] for a in env.agents}))
        step += 1
        if step % every == 0 or not env.agents:
            frames.append(env.render())
    fps = 1.0 / (every * env.scenario.dt) if fps is None else float(fps)
    return write_video(path, frames, fps)
