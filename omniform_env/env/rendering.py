"""Top-down rendering with each follower's camera image as an inset (matplotlib; pygame for windows; NumPy for videos).

:class:`FormationRenderer` draws with matplotlib (titles, axes, a legend; ``render()``), and
:class:`RasterRenderer` draws the same scene with NumPy alone, without text, in about a
millisecond a frame: the rollout videos of ``evaluate --video`` are drawn with it.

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

__all__ = ["FormationRenderer", "RasterRenderer", "follower_colour", "track_segments", "SEGMENT_COLOURS"]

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


class _CameraInsets:
    """The camera images of the insets: the observation mode's own, else rendered at ``sensor.image_size``."""

    def _init_cameras(self, scenario: Scenario) -> None:
        cfg = SensorConfig.from_dict(scenario.sensor)
        self._cameras = None                    # an inset renderer, built when a mode has no images of its own
        self._image_size = cfg.image_size
        self._window = cfg.window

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


class FormationRenderer(_CameraInsets):
    """Draws one world: robots as oriented triangles (leaders red), trails, image insets."""

    def __init__(self, scenario: Scenario, human: bool = False, fps: int = 20, size=(960, 640)):
        require("matplotlib", "render")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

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
        self._init_cameras(scenario)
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


_RGB = {"tab:red": (214, 39, 40), "tab:green": (44, 160, 44), "tab:blue": (31, 119, 180),
        "tab:orange": (255, 127, 14), "tab:purple": (148, 103, 189), "tab:brown": (140, 86, 75),
        "tab:pink": (227, 119, 194), "tab:olive": (188, 189, 34), "tab:cyan": (23, 190, 207)}
"""The matplotlib ``tab:`` colours as RGB, for :class:`RasterRenderer`."""


class RasterRenderer(_CameraInsets):
    """Draws one world with NumPy: the top-down view (left) and each follower's camera inset (right), no text.

    The scene of :class:`FormationRenderer`, at simulator speed: robots as oriented
    triangles (leaders red and larger, followers in their colours), their trails, a
    grid of one mirror height, a bar of the episode's progress along the top; each inset
    is the follower's camera image with the horizon (r = 1), the sensor edge (r_max), the
    blind disk (r < r_min), the desired pixel (black x), the followed robot's true pixel
    (red dot), its observed pixel (``+`` in the follower's colour) and, in ``image_segmented``,
    the tracked points coloured by segment. ``size``: ``(width, height)`` of the frame.
    """

    def __init__(self, scenario: Scenario, size=(720, 480)):
        self.scenario = scenario
        W, H = int(size[0]), int(size[1])
        F = len(scenario.followers)
        self.panel = min(H, W - 120)                       # the top-down view: a square on the left
        if self.panel < 60:
            raise ValueError(f"RasterRenderer needs a frame of at least 180 x 60 pixels, got {size}")
        self.size = (W, H)
        self.inset = max(16, min((W - self.panel - 8), (H - 4) // F - 4))
        self._init_cameras(scenario)
        q = self.inset
        u = (np.arange(q) + 0.5) / q * 2.0 - 1.0            # inset pixel centres in image coordinates
        x, y = np.meshgrid(u, -u)                           # row 0 is y = +1 (origin upper)
        r = np.hypot(x, y)
        ring = 1.5 * 2.0 / q
        # the circles of every inset, grey levels at flat pixel indices: one assignment per frame
        level = np.full((q, q), -1)
        level[np.abs(r - 1.0) < ring] = 150                               # horizon
        level[np.abs(r - scenario.r_max) < ring] = 70                     # sensor edge
        level[r < scenario.r_min] = 205                                   # blind disk
        self._overlay_index = np.flatnonzero(level >= 0)
        self._overlay_level = level.ravel()[self._overlay_index].astype(np.uint8)
        self._image_index: dict[int, np.ndarray] = {}                     # camera size S -> flat nearest pixels

    # ---------------------------------------------------------------- primitives

    @staticmethod
    def _dots(frame, rows, cols, colour, radius: int = 0, clip=None) -> None:
        """Square dots of half-width ``radius`` at integer pixel ``rows, cols`` (outside ``clip`` dropped)."""
        r0, r1, c0, c1 = clip if clip is not None else (0, frame.shape[0], 0, frame.shape[1])
        rows, cols = np.asarray(rows, int).ravel(), np.asarray(cols, int).ravel()
        for dr in range(-radius, radius + 1):
            for dc in range(-radius, radius + 1):
                rr, cc = rows + dr, cols + dc
                ok = (rr >= r0) & (rr < r1) & (cc >= c0) & (cc < c1)
                frame[rr[ok], cc[ok]] = colour

    def _segment(self, frame, a, b, colour, clip, radius: int = 0) -> None:
        """A straight line from pixel ``a`` to ``b`` ((row, col) each)."""
        n = int(max(abs(b[0] - a[0]), abs(b[1] - a[1]))) + 1
        t = np.linspace(0.0, 1.0, n)
        self._dots(frame, np.rint(a[0] + t * (b[0] - a[0])), np.rint(a[1] + t * (b[1] - a[1])), colour, radius,
                   clip)

    @staticmethod
    def _triangle(frame, corners, colour, clip) -> None:
        """Fill the triangle of ``corners`` ``(3, 2)`` (row, col) inside ``clip``."""
        r0, r1, c0, c1 = clip
        lo = np.maximum(np.floor(corners.min(axis=0)).astype(int), [r0, c0])
        hi = np.minimum(np.ceil(corners.max(axis=0)).astype(int) + 1, [r1, c1])
        if np.any(hi <= lo):
            return
        rr, cc = np.mgrid[lo[0]:hi[0], lo[1]:hi[1]]
        p = np.stack([rr + 0.5, cc + 0.5], axis=-1)
        a, b, c = corners

        def side(u, v):
            return (v[1] - u[1]) * (p[..., 0] - u[0]) - (v[0] - u[0]) * (p[..., 1] - u[1])

        s1, s2, s3 = side(a, b), side(b, c), side(c, a)
        inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
        frame[rr[inside], cc[inside]] = colour

    # ---------------------------------------------------------------- the frame

    def draw(self, world, trail: np.ndarray, true_pixels: np.ndarray, measured_pixels=None,
             obs_model=None) -> np.ndarray:
        """Render world 0 as ``(H, W, 3)`` uint8; arguments as :meth:`FormationRenderer.draw`."""
        sc = self.scenario
        W, H = self.size
        P = self.panel
        frame = np.full((H, W, 3), 255, np.uint8)
        clip = (0, P, 0, P)
        poses = world.poses[0]
        L = world.num_leaders
        centre = poses[:, :2].mean(axis=0)
        span = max(4.0, 1.3 * np.ptp(poses[:, :2], axis=0).max())
        scale = P / (2.0 * span)                            # pixels per mirror height

        def pixel(xy):
            xy = np.asarray(xy, dtype=np.float64)
            return np.stack([P / 2 - (xy[..., 1] - centre[1]) * scale, P / 2 + (xy[..., 0] - centre[0]) * scale], -1)

        for k in range(int(np.floor(centre[0] - span)), int(np.ceil(centre[0] + span)) + 1):   # grid, 1 apart
            col = int(round(P / 2 + (k - centre[0]) * scale))
            if 0 <= col < P:
                frame[:P, col] = (235, 235, 235)
        for k in range(int(np.floor(centre[1] - span)), int(np.ceil(centre[1] + span)) + 1):
            row = int(round(P / 2 - (k - centre[1]) * scale))
            if 0 <= row < P:
                frame[row, :P] = (235, 235, 235)
        colours = [_RGB["tab:red"] if j < L else _RGB[follower_colour(j - L)] for j in range(world.num_robots)]
        trail = np.asarray(trail, dtype=np.float64)
        for j in range(world.num_robots):
            t = np.rint(pixel(trail[:, j, :2]))
            light = tuple(int(255 - 0.45 * (255 - v)) for v in colours[j])
            self._dots(frame, t[:, 0], t[:, 1], light, 0, clip)
        shape = np.array([[1.6, 0.0], [-1.0, 0.9], [-1.0, -0.9]])
        for j in range(world.num_robots):
            x, y, th = poses[j]
            c, s = np.cos(th), np.sin(th)
            size = sc.robot_radius * (1.5 if j < L else 1.0)
            corners = pixel(shape * size @ np.array([[c, s], [-s, c]]) + [x, y])
            self._triangle(frame, corners, colours[j], clip)
        progress = float(world.time[0]) / max(sc.duration, 1e-12)
        frame[:4, :int(round(P * min(max(progress, 0.0), 1.0)))] = (120, 120, 120)
        frame[:, P:P + 2] = (200, 200, 200)

        images = self.camera_images(world, obs_model)
        points = getattr(obs_model, "last_points", None)
        estimates = getattr(obs_model, "last_estimates", None)
        q = self.inset
        S = images.shape[-1]
        if S not in self._image_index:
            index = np.minimum((np.arange(q) * S) // q, S - 1)
            self._image_index[S] = (index[:, None] * S + index[None, :]).ravel()
        for i in range(len(sc.followers)):
            top, left = 4 + i * (q + 4), P + 6
            grey = images[i].ravel().take(self._image_index[S])
            grey[self._overlay_index] = self._overlay_level
            frame[top:top + q, left:left + q] = grey.reshape(q, q)[..., None]
            box = (top, top + q, left, left + q)

            def at(xy, top=top, left=left):
                xy = np.asarray(xy, dtype=np.float64)
                return np.rint(np.stack([top + (1.0 - xy[..., 1]) * q / 2, left + (xy[..., 0] + 1.0) * q / 2], -1))

            if points is not None and estimates is not None:
                p, _, moving = track_segments(points[i], estimates["own_motion"][i], sc.z_ground, self._window)
                for seg, sel in (("static", ~moving), ("moving", moving)):
                    rc = at(p[sel])
                    self._dots(frame, rc[:, 0], rc[:, 1], _RGB[SEGMENT_COLOURS[seg]], 1, box)
            d = at(world.desired[i])
            for sign in (-1, 1):
                self._segment(frame, d + [-4, -4 * sign], d + [4, 4 * sign], (0, 0, 0), box)
            t = at(true_pixels[i])
            self._dots(frame, [t[0]], [t[1]], _RGB["tab:red"], 2, box)
            if measured_pixels is not None and np.all(np.isfinite(measured_pixels[i])):
                m = at(measured_pixels[i])
                colour = _RGB[follower_colour(i)]
                self._segment(frame, m + [-5, 0], m + [5, 0], colour, box)
                self._segment(frame, m + [0, -5], m + [0, 5], colour, box)
            frame[top:top + q, left - 2:left] = colours[L + i]      # the follower's colour beside its inset
        return frame

    def close(self) -> None:
        self._cameras = None
