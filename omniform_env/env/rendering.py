"""Top-down rendering with each follower's camera image as an inset (matplotlib; pygame for windows).

Each inset shows what that follower's camera sees (:mod:`omniform_env.vision.render`):
the images the observation mode works on when it has them (``image``,
``image_segmented``), else an image rendered for the inset at
``sensor.image_size`` pixels. In the ``image_segmented`` mode the tracked points
and their newest flows are drawn over it, coloured by segment: static floor
(the flow eq. (14)'s own-motion estimate explains) or moving.
"""

from __future__ import annotations

import numpy as np

from ..extras import require
from ..geometry.camera import interaction_matrices
from ..sim.scenario import Scenario
from ..vision.config import SensorConfig
from ..vision.render import ImageRenderer

__all__ = ["FormationRenderer", "follower_colour", "track_segments", "SEGMENT_COLOURS"]

SEGMENT_COLOURS = {"static": "tab:cyan", "moving": "tab:red"}
"""Colours of the tracked points in the insets: explained by the static floor's flow (eq. 14) or not."""


def track_segments(points: np.ndarray, own_motion: np.ndarray, z_ground: float, window: int,
                   threshold: float = 0.01, relative: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Usable tracks of one camera and their segment: ``(pixels (n, 2), flows (n, 2), moving (n,))``.

    ``points``: ``(K, 2 + 2m + 1)`` in the feature sensor's layout; ``own_motion``:
    the (v_f, omega_f) estimate of eq. (14). A track is *moving* when its newest flow
    differs from the static floor's, H(p) u_f (eq. 12), by more than ``threshold``
    image units / s plus ``relative`` times the static flow (a display of the
    segmentation, not the pipeline's own decision).
    """
    ok = points[:, -1] > 0.5
    p = points[ok, :2]
    flows = points[ok, 2 + 2 * (window - 1):2 + 2 * window]
    H, _ = interaction_matrices(p, z_ground)
    static = np.einsum("kij,j->ki", H, np.asarray(own_motion, dtype=np.float64))
    moving = np.linalg.norm(flows - static, axis=-1) > threshold + relative * np.linalg.norm(static, axis=-1)
    return p, flows, moving

FOLLOWER_COLOURS = ["tab:green", "tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink",
                    "tab:olive", "tab:cyan"]


def follower_colour(i: int) -> str:
    return FOLLOWER_COLOURS[i % len(FOLLOWER_COLOURS)]


class FormationRenderer:
    """Draws one world: robots as oriented triangles (leaders red), trails, image insets."""

    def __init__(self, scenario: Scenario, human: bool = False, fps: int = 20, size=(960, 640)):
        require("matplotlib", "render")
        from matplotlib.figure import Figure
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.scenario = scenario
        self.size = size
        self.fig = Figure(figsize=(size[0] / 80, size[1] / 80), dpi=80)
        self.canvas = FigureCanvasAgg(self.fig)
        F = len(scenario.followers)
        self.ax = self.fig.add_axes([0.07, 0.08, 0.57, 0.86])
        cols = 1 if F <= 3 else 2
        rows = int(np.ceil(F / cols))
        top, bottom = 0.95, 0.30  # the insets above, their legend below
        self.insets = []
        for i in range(F):
            r, c = divmod(i, cols)
            w = 0.3 / cols
            h = min((top - bottom) / rows, 0.45)
            self.insets.append(self.fig.add_axes([0.68 + c * (w + 0.01), top - (r + 1) * h, w, h * 0.85]))
        self._inset_legend()
        self.human = human
        self.fps = fps
        cfg = SensorConfig.from_dict(scenario.sensor)
        self._cameras = None                    # an inset renderer, built when a mode has no images of its own
        self._image_size = cfg.image_size
        self._window = cfg.window
        self._screen = None
        self._clock = None

    def _inset_legend(self) -> None:
        """One legend for the markers and circles of every image inset (drawn once)."""
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        sc = self.scenario
        handles = [Line2D([], [], marker="x", color="k", ls="none", ms=8, label="desired pixel (r_d, alpha_d)"),
                   Line2D([], [], marker="o", color="tab:red", ls="none", ms=6, label="followed robot, true pixel"),
                   Line2D([], [], marker="+", color="0.2", ls="none", ms=10, label="followed robot, observed pixel"),
                   Patch(color="0.8", label=f"blind disk r < r_min = {sc.r_min:g}"),
                   Line2D([], [], color="0.3", lw=0.8, label=f"sensor edge r = r_max = {sc.r_max:g}"),
                   Line2D([], [], color="0.6", lw=0.8, label="horizon r = 1"),
                   Line2D([], [], color=SEGMENT_COLOURS["static"], lw=1.5, label="tracked flow: static floor"),
                   Line2D([], [], color=SEGMENT_COLOURS["moving"], lw=1.5, label="tracked flow: moving")]
        self.fig.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.67, 0.02), fontsize=8, frameon=False,
                        title="image insets (image coordinates)", title_fontsize=8)

    def _robot(self, ax, pose, colour, scale):
        x, y, th = pose
        pts = np.array([[1.6, 0.0], [-1.0, 0.9], [-1.0, -0.9]]) * scale
        c, s = np.cos(th), np.sin(th)
        pts = pts @ np.array([[c, s], [-s, c]]) + [x, y]
        ax.fill(pts[:, 0], pts[:, 1], color=colour, zorder=3)

    def camera_images(self, world, obs_model=None) -> np.ndarray:
        """World 0's camera images ``(F, S, S)`` uint8: the mode's own when it has them, else rendered here."""
        images = getattr(obs_model, "last_images", None)
        if images is not None:
            return images[0]
        if self._cameras is None:
            sc = self.scenario
            body = SensorConfig.from_dict(sc.sensor).body_height
            self._cameras = ImageRenderer(sc, world.follower_index, self._image_size, body_height=body)
        return self._cameras.render(world.poses[:1])[0]

    def draw(self, world, trail: np.ndarray, true_pixels: np.ndarray, measured_pixels=None,
             obs_model=None) -> np.ndarray:
        """Render world 0; ``trail``: ``(T, N, 3)`` past poses; pixels: ``(F, 2)``. Returns RGB array.

        ``obs_model``: the environment's observation mode, for its camera images and tracked points (optional).
        """
        sc = self.scenario
        L = world.num_leaders
        poses = world.poses[0]
        ax = self.ax
        ax.clear()
        scale = sc.robot_radius
        for j in range(world.num_robots):
            colour = "tab:red" if j < L else follower_colour(j - L)
            ax.plot(trail[:, j, 0], trail[:, j, 1], color=colour, lw=1.0, alpha=0.6)
            self._robot(ax, poses[j], colour, scale * (1.5 if j < L else 1.0))
        centre = poses[:, :2].mean(axis=0)
        span = max(4.0, 1.3 * np.ptp(poses[:, :2], axis=0).max())
        ax.set_xlim(centre[0] - span, centre[0] + span)
        ax.set_ylim(centre[1] - span, centre[1] + span)
        ax.set_aspect("equal")
        ax.set_title(f"{sc.name}  t = {float(world.time[0]):.2f} s  (leaders red; trails: past positions)")
        ax.set_xlabel("X [mirror heights]")
        ax.set_ylabel("Y [mirror heights]")
        ax.grid(alpha=0.3)
        circle = np.linspace(0, 2 * np.pi, 100)
        images = self.camera_images(world, obs_model)
        points = getattr(obs_model, "last_points", None)
        estimates = getattr(obs_model, "last_estimates", None)
        for i, inset in enumerate(self.insets):
            inset.clear()
            # the camera image, column ~ x and row ~ -y (omniform_env.vision.render): the inset's own axes
            inset.imshow(images[i], cmap="gray", vmin=0, vmax=255, extent=(-1, 1, -1, 1), origin="upper",
                         interpolation="antialiased")
            if points is not None and estimates is not None:
                p, fl, moving = track_segments(points[i], estimates["own_motion"][i], sc.z_ground, self._window)
                for seg, sel in (("static", ~moving), ("moving", moving)):
                    inset.quiver(p[sel, 0], p[sel, 1], fl[sel, 0], fl[sel, 1], color=SEGMENT_COLOURS[seg],
                                 angles="xy", scale_units="xy", scale=2.0, width=0.006)
            inset.plot(np.cos(circle), np.sin(circle), color="0.6", lw=0.8)  # horizon
            inset.plot(sc.r_max * np.cos(circle), sc.r_max * np.sin(circle), color="0.3", lw=0.8)
            inset.fill(sc.r_min * np.cos(circle), sc.r_min * np.sin(circle), color="0.8")
            inset.plot(*world.desired[i], marker="x", color="k", ms=8)
            inset.plot(*true_pixels[i], marker="o", color="tab:red", ms=6)
            if measured_pixels is not None:
                inset.plot(*measured_pixels[i], marker="+", color=follower_colour(i), ms=10)
            inset.set_xlim(-1.05, 1.05)
            inset.set_ylim(-1.05, 1.05)
            inset.set_aspect("equal")
            inset.set_xticks([])
            inset.set_yticks([])
            inset.set_title(sc.followers[i].name, fontsize=9, color=follower_colour(i))
        self.canvas.draw()
        frame = np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            self._show(frame)
        return frame

    def _show(self, frame: np.ndarray) -> None:
        pygame = require("pygame", "render")
        if self._screen is None:
            pygame.init()
            self._screen = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
            pygame.display.set_caption(f"omniform_env: {self.scenario.name}")
            self._clock = pygame.time.Clock()
        pygame.event.pump()
        self._screen.blit(pygame.surfarray.make_surface(frame.swapaxes(0, 1)), (0, 0))
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            import pygame

            pygame.display.quit()
            self._screen = None
