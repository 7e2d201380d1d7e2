"""The paper's Figure 2 from pixels: a rendered frame, the optical flow measured in it, and its segmentation.

:func:`figure2_from_pixels` runs the V-formation in the ``image_segmented`` mode with
the reference policy, stops at ``time`` seconds, and draws for one follower: (a) the
camera image it rendered, (b) the tracked points with their measured flows
(Lucas-Kanade, :mod:`omniform_env.perception.flow`), (c) the same points coloured by
segment (static floor, the flow eq. (14)'s own-motion estimate explains, or moving)
with the followed robot's estimated and true pixels. Needs the ``vision`` and
``plots`` extras.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..env.layouts import SUMMARY_FIELDS
from ..env.registration import make
from ..env.rendering import SEGMENT_COLOURS, track_segments
from ..extras import require
from ..policies.reference import FeedbackLinearizationPolicy

__all__ = ["figure2_from_pixels"]


def figure2_from_pixels(out: str | Path, *, scenario: str = "v_formation", seed: int = 0, time: float = 20.0,
                        follower: int = 0, **overrides) -> dict:
    """Write ``figure2_pixels.png`` and ``results.json`` (what the figure shows, in numbers) into ``out``."""
    require("matplotlib", "plots")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = make(scenario, obs_mode="image_segmented", **overrides)
    obs, _ = env.reset(seed=seed)
    policy = FeedbackLinearizationPolicy(env)
    steps = int(round(time / env.scenario.dt))
    for _ in range(steps):
        if not env.agents:
            break
        obs, *_ = env.step(policy(obs))
    model = env.batch.obs_model
    image = model.last_images[0, follower]
    points = model.last_points[follower]
    own = model.last_estimates["own_motion"][follower]
    window = model.config.window
    p, flows, moving = track_segments(points, own, env.scenario.z_ground, window)
    agent = env.possible_agents[follower]
    estimate = np.asarray(obs[agent])[SUMMARY_FIELDS["pixel"]] if agent in obs else np.full(2, np.nan)
    truth = env.world.followed_pixel()[0, follower]

    fig, axes = plt.subplots(1, 3, figsize=(15, 5.2))
    titles = ["(a) rendered paracatadioptric image", "(b) optical flow of the tracked points (Lucas-Kanade)",
              "(c) segmentation: static floor / moving"]
    for ax, title in zip(axes, titles):
        ax.imshow(image, cmap="gray", vmin=0, vmax=255, extent=(-1, 1, -1, 1), origin="upper",
                  alpha=1.0 if ax is axes[0] else 0.35)
        ax.set_title(title, fontsize=10)
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_aspect("equal")
        ax.set_xlabel("x [image]")
    axes[0].set_ylabel("y [image]")
    axes[1].quiver(p[:, 0], p[:, 1], flows[:, 0], flows[:, 1], color="tab:blue", angles="xy", scale_units="xy",
                   scale=2.0, width=0.004)
    for seg, sel in (("static", ~moving), ("moving", moving)):
        axes[2].quiver(p[sel, 0], p[sel, 1], flows[sel, 0], flows[sel, 1], color=SEGMENT_COLOURS[seg],
                       angles="xy", scale_units="xy", scale=2.0, width=0.004, label=f"{seg} ({int(sel.sum())})")
    axes[2].plot(*truth, "o", mfc="none", mec="k", ms=12, label="followed robot, true pixel")
    axes[2].plot(*estimate, "+", color="k", ms=14, label="followed robot, estimated pixel")
    axes[2].legend(loc="lower left", fontsize=8)
    t = float(env.world.time[0])
    fig.suptitle(f"{env.scenario.name}, {agent}, t = {t:.2f} s: from pixels to segments "
                 f"(flows drawn as 0.5 s of motion)", fontsize=11)
    fig.tight_layout()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "figure2_pixels.png", dpi=100)
    plt.close(fig)
    result = {"scenario": scenario, "seed": seed, "time": t, "follower": agent, "points": int(len(p)),
              "moving": int(moving.sum()), "estimated_pixel": [float(v) for v in estimate],
              "true_pixel": [float(v) for v in truth], "own_motion_estimate": [float(v) for v in own],
              "command": [float(v) for v in env.world.follower_inputs()[0, follower]],
              "image_size": int(image.shape[0]), "overrides": overrides}
    (out / "results.json").write_text(json.dumps(result, indent=2))
    env.close()
    return result
