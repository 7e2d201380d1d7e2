"""Optical flow from the rendered images: pyramidal Lucas-Kanade tracks in the feature sensor's layout.

:class:`ImageFlowTracker` turns each camera's stream of images
(:mod:`omniform_env.vision.render`) into what
:class:`~omniform_env.vision.sensor.FeatureSensor` gives: ``K`` tracked points per
camera with their current pixel and the flows over the last ``m`` frames, in the
paper's normalised image coordinates (image units and image units per second), so
the same :class:`~omniform_env.perception.tracker.VisionPipeline` (eq. 14, the
segmentation, eq. 15) runs on either.

Per step: every live track is followed from the last image to the new one by
OpenCV's pyramidal Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``; the last image first
warped by the motion the last command predicts for the static floor, eq. 12, then
a :data:`LK_WINDOW` pass and a :data:`REFINE_WINDOW` refinement), checked by
tracking back (forward-backward error below :data:`FB_MAX_PX` pixels) and kept
while it stays in the sensor annulus ``r_min <= r < r_max``; the free track slots
are refilled with Shi-Tomasi corners (``cv2.goodFeaturesToTrack``) away from the
live tracks. A track is usable, as in the feature sensor, when it has been
followed through every frame of the window. OpenCV works on one image at a
time, and each camera's images go to it alone (the NumPy work around the calls is
batched): a camera's tracks are then the same whatever batch it is in. (Images
stacked into one mosaic were not: a point's float32 coordinates in a tall image
round differently, so Lucas-Kanade's iterations stop elsewhere, and the corner
search's threshold was the whole mosaic's.) Needs the ``vision`` extra (``opencv-python-headless``).
"""

from __future__ import annotations

import numpy as np

from ..extras import require
from ..geometry.camera import interaction_matrices
from ..vision.config import SensorConfig
from ..vision.render import image_to_pixel, pixel_to_image

__all__ = [
    "ImageFlowTracker", "FollowedPixelFilter", "CALIBRATED_FLOW_NOISE_PX", "calibrated_flow_noise",
    "PIXEL_ESTIMATES", "PIXEL_TIME_CONSTANT", "MARKER_TIME_CONSTANT", "MARKER_WINDOW", "MARKER_GATE_PX",
    "MARKER_CENTROID_GATE_PX", "FB_MAX_PX", "LK_WINDOW", "LK_LEVELS", "CORNER_QUALITY", "CORNER_DISTANCE_PX",
    "DETECTION_RINGS", "REFINE_WINDOW", "TRACK_RADIUS",
]

FB_MAX_PX = 0.5
"""A track is dropped when tracking it back lands more than this far from where it started [pixels]."""
LK_WINDOW = 15
"""Lucas-Kanade window side [pixels of the image]."""
LK_LEVELS = 3
"""Pyramid levels above the image (motions up to about 2^3 windows)."""
CORNER_QUALITY = 0.01
"""Shi-Tomasi threshold relative to the camera's best corner in the ring searched."""
CORNER_DISTANCE_PX = 1.0
"""Fewest pixels between a new corner and a live track."""
TRACK_RADIUS = 0.8
"""Tracks are kept inside this image radius at most (beyond, a pixel sees over a mirror height of floor:
Lucas-Kanade's flows there are twice as noisy, with long tails)."""
REFINE_WINDOW = 5
"""Window [pixels] of the second, single-level Lucas-Kanade pass that refines every track (0: none)."""
DETECTION_RINGS = 4
"""New corners are sought in this many rings of the annulus, each with its share of the track slots."""
CALIBRATED_FLOW_NOISE_PX = 0.065
"""The tracker's flow noise [pixels per frame and component] at 512 px with the default
:data:`FB_MAX_PX`: :func:`~omniform_env.perception.image_scenes.calibrate_flow_noise` on five
robot-free scenes (seeds 1000-1004, r_min 0.1, r_max 0.9, dt 0.05 s): 0.00509 image units/s
(0.00492 on seeds 1005-1009). :func:`calibrated_flow_noise` converts it to other image sizes."""


def calibrated_flow_noise(size: int, dt: float) -> float:
    """:data:`CALIBRATED_FLOW_NOISE_PX` in image units per second for images of ``size`` pixels and frames ``dt``
    apart."""
    return CALIBRATED_FLOW_NOISE_PX * (2.0 / size) / dt


class ImageFlowTracker:
    """Lucas-Kanade tracks on ``B`` cameras' images -> ``points (B, K, 2 + 2m + 1)``, ``frames (B,)`` (module
    docstring).

    ``config``: the sensor settings (``window`` m, ``max_features`` K); ``fb_max_px``: the
    forward-backward check's threshold [pixels] (default :data:`FB_MAX_PX`);
    ``size``: image side [pixels]; ``dt``: seconds between frames; ``r_min``,
    ``r_max``: the sensor annulus in image units (tracks stay inside
    min(r_max, :data:`TRACK_RADIUS`)); ``z_ground``: the floor (for the
    search's starting guess, :meth:`update`). Call :meth:`reset` with the
    first images of the cameras to (re)start, then :meth:`update` with each new
    frame. The layout of ``points`` is the feature sensor's: current pixel, the
    m flows oldest first (zero where the window is not yet full), valid flag;
    rows of unusable tracks are all zero.
    """

    def __init__(self, config: SensorConfig, size: int, dt: float, r_min: float, r_max: float, batch: int = 1,
                 z_ground: float = -1.0, fb_max_px: float = FB_MAX_PX):
        self.cv2 = require("cv2", "vision")
        self.fb_max_px = float(fb_max_px)
        if not self.fb_max_px > 0.0:
            raise ValueError(f"fb_max_px must be > 0, got {fb_max_px!r}")
        self.config = config
        self.m, self.K = config.window, config.max_features
        self.size, self.dt = int(size), float(dt)
        self.r_min, self.r_max = float(r_min), min(float(r_max), TRACK_RADIUS)
        self.z_ground = float(z_ground)
        self._h_fields = None
        self.pixel = 2.0 / self.size                                      # one pixel in image units
        self.batch = int(batch)
        S, B, K = self.m + 1, self.batch, self.K
        self.hist = np.zeros((S, B, K, 2))                                 # ring of positions, image units
        self.head = np.zeros(B, dtype=np.int64)                            # each camera's newest slot
        self.run = np.zeros((B, K), dtype=np.int64)                        # frames in a row the track was followed
        self.frames = np.zeros(B, dtype=np.int64)
        self.prev = None
        r = np.sqrt((pixel_to_image(np.stack(np.meshgrid(np.arange(self.size), np.arange(self.size)), -1)
                                    .reshape(-1, 2), self.size) ** 2).sum(-1)).reshape(self.size, self.size)
        # corners are sought a window inside the annulus (a window on the dark disk or rim tracks badly)
        margin = 0.5 * LK_WINDOW * self.pixel
        inner, outer = self.r_min + margin, self.r_max
        edges = np.sqrt(np.linspace(inner ** 2, outer ** 2, DETECTION_RINGS + 1))     # equal areas
        # each ring's pixels, as flat indices into an image (ascending)
        self._rings = [np.flatnonzero((r >= lo) & (r < hi)) for lo, hi in zip(edges[:-1], edges[1:])]

    # ------------------------------------------------------------------ public

    def reset(self, images, rows=None) -> None:
        """Start afresh on the cameras ``rows`` (``(B,)`` bool, all when None) with their first ``images (B, size,
        size)``.

        ``images`` holds every camera's current image; only the rows restart.
        """
        imgs = self._check(images)
        sel = np.ones(self.batch, bool) if rows is None else np.asarray(rows, dtype=bool).reshape(self.batch)
        self.run[sel] = 0
        self.frames[sel] = 0
        self.hist[:, sel] = 0.0
        if self.prev is None:
            self.prev = imgs.copy()
        self.prev[sel] = imgs[sel]
        self._detect(np.flatnonzero(sel), imgs[sel])

    def update(self, images, rows=None, motion=None) -> tuple[np.ndarray, np.ndarray]:
        """Follow the tracks of cameras ``rows`` (all when None) into ``images (B, size, size)``; return :meth:`points`.

        Cameras not in ``rows`` keep their tracks as they are (no new frame).
        ``motion``: optional ``(B, 2)`` (v_f, omega_f) the cameras were commanded over
        the step: the search for each track then starts where a static floor point
        would have moved (eq. 12's H u_f over dt), so that fast turns and dashes stay
        within the Lucas-Kanade basin. It only seeds the search: the flows are
        what the images say.
        """
        imgs = self._check(images)
        if self.prev is None:
            raise RuntimeError("ImageFlowTracker.update() called before reset()")
        S = self.m + 1
        cams = np.arange(self.batch) if rows is None else np.flatnonzero(np.asarray(rows, dtype=bool))
        if cams.size == 0:
            return self.points(), self.frames.copy()
        n = cams.size
        head = self.head[cams]
        run = self.run[cams]
        i, k = np.nonzero(run > 0)                                         # i: index into cams (ascending)
        new_pos = np.zeros((n, self.K, 2))
        ok = np.zeros((n, self.K), dtype=bool)
        if i.size:
            start = self.hist[head[i], cams[i], k]
            if motion is None:
                q0 = image_to_pixel(start, self.size)
            else:
                # the last image warped by the static floor's predicted motion (q <- prev(q - d(q))): what is
                # left for Lucas-Kanade is the small residual, on patches the camera's turn no longer deforms
                u = np.asarray(motion, dtype=np.float64).reshape(self.batch, 2)[cams]
                q0 = image_to_pixel(self._warped_position(start, u[i]), self.size)
            q0 = q0.astype(np.float32)
            p1 = np.empty_like(q0)
            good = np.empty(i.size, dtype=bool)
            bounds = np.searchsorted(i, np.arange(n + 1))
            for c in np.flatnonzero(np.diff(bounds)):                    # OpenCV: one camera's images at a time
                lo, hi = bounds[c], bounds[c + 1]
                prev = self.prev[cams[c]] if motion is None else self._warp(self.prev[cams[c]], u[c])
                p1[lo:hi], good[lo:hi] = self._follow(prev, imgs[cams[c]], q0[lo:hi])
            pos = pixel_to_image(p1.astype(np.float64), self.size)
            r = np.sqrt((pos ** 2).sum(-1))
            good &= (r >= self.r_min) & (r < self.r_max)
            new_pos[i, k] = pos
            ok[i, k] = good
        head = (head + 1) % S
        self.head[cams] = head
        self.hist[head, cams] = np.where(ok[..., None], new_pos, 0.0)
        self.run[cams] = np.where(ok, np.minimum(run, self.m) + 1, 0)
        self.frames[cams] = np.minimum(self.frames[cams] + 1, self.m)
        self._detect(cams, imgs[cams])
        self.prev[cams] = imgs[cams]
        return self.points(), self.frames.copy()

    def points(self) -> np.ndarray:
        """The current tracks in the feature sensor's layout, ``(B, K, 2 + 2m + 1)`` (class docstring)."""
        m, S = self.m, self.m + 1
        B, K = self.batch, self.K
        order = (self.head[None, :] - np.arange(m, -1, -1)[:, None]) % S     # (S, B), oldest first
        window = self.hist[order, np.arange(B)[None, :]]                     # (S, B, K, 2)
        flows = (window[1:] - window[:-1]) / self.dt                        # (m, B, K, 2)
        usable = self.run >= (self.frames + 1)[:, None]
        full = np.arange(m)[:, None] >= (m - self.frames)[None, :]         # (m, B): both frames in the window
        flows = flows * full[:, :, None, None]
        out = np.zeros((B, K, 2 + 2 * m + 1))
        out[..., :2] = window[-1]
        out[..., 2:2 + 2 * m] = np.moveaxis(flows, 0, 2).reshape(B, K, 2 * m)
        out[..., -1] = usable
        out[~usable] = 0.0
        return out

    # ------------------------------------------------------------------ internals

    def _static_displacement(self, p: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Eq. (12)'s motion of a static floor point at ``p (..., 2)`` over one step of the camera's ``u (..., 2)``: dt
        H(p) u."""
        H, _ = interaction_matrices(p, self.z_ground)
        return self.dt * np.einsum("...ij,...j->...i", H, u)

    def _warped_position(self, p: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Where the point ``p (M, 2)`` of the last image lies in the warped one: q with q - d(q) = p (two Newton
        steps)."""
        q = p + self._static_displacement(p, u)
        for _ in range(2):
            q = q + (p - (q - self._static_displacement(q, u)))
        return q

    def _follow(self, prev: np.ndarray, cur: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One camera's tracks from pixels ``q0 (M, 2)`` of ``prev`` into ``cur``: their pixels ``(M, 2)`` and ``good
        (M,)``.

        A :data:`LK_WINDOW` pyramidal pass, a :data:`REFINE_WINDOW` refinement from its
        answer, and the forward-backward check (good: both found, back within ``fb_max_px``).
        """
        cv2 = self.cv2
        p0 = q0.reshape(-1, 1, 2)
        params = dict(winSize=(LK_WINDOW, LK_WINDOW), maxLevel=LK_LEVELS, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                      criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, p0.copy(), **params)
        if REFINE_WINDOW:
            # a second pass in a small window, from the first's answer: a floor point next to a robot no
            # longer has the robot's high-contrast target in its window (and is no longer dragged along)
            p1r, st_r, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, p1.copy(),
                                                    **dict(params, winSize=(REFINE_WINDOW, REFINE_WINDOW), maxLevel=0))
            refined = st_r.reshape(-1) == 1
            p1[refined] = p1r[refined]
        # the check starts at the answer it should find: one pyramid level above the image is enough, and
        # coarser ones let the floor around a small robot pull the window away
        back, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, p1, p0.copy(), **dict(params, maxLevel=1))
        fb = np.sqrt(((back - p0) ** 2).sum(-1)).reshape(-1)
        good = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1) & (fb < self.fb_max_px)
        return p1.reshape(-1, 2), good

    def _warp(self, image: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One camera's image warped by the static floor's motion under its command ``u (2,)``: ``prev(q - d(q))``."""
        cv2 = self.cv2
        if self._h_fields is None:
            grid = pixel_to_image(np.stack(np.meshgrid(np.arange(self.size), np.arange(self.size)), -1)
                                  .reshape(-1, 2).astype(np.float64), self.size)
            inside = (grid ** 2).sum(-1) < 1.0
            H, _ = interaction_matrices(np.where(inside[:, None], grid, 0.0), self.z_ground)
            H = np.where(inside[:, None, None], H, 0.0) * (self.size / 2.0)
            # pixel-unit fields: (u, v) = (x, -y) scaled; columns v_f and omega_f of H
            fields = np.stack([H[:, 0, :], -H[:, 1, :]], 1)
            self._h_fields = fields.reshape(self.size, self.size, 2, 2).astype(np.float32)
            base = np.stack(np.meshgrid(np.arange(self.size), np.arange(self.size)), -1).astype(np.float32)
            self._base = base
        maps = self._base - self.dt * np.einsum("hwij,j->hwi", self._h_fields, u.astype(np.float32))   # pixels
        return cv2.remap(image, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def _check(self, images) -> np.ndarray:
        imgs = np.asarray(images)
        shape = (self.batch, self.size, self.size)
        if imgs.shape != shape or imgs.dtype != np.uint8:
            raise ValueError(f"images must be uint8 of shape {shape}, got {imgs.dtype} {imgs.shape}")
        return imgs

    def _detect(self, cams: np.ndarray, imgs: np.ndarray) -> None:
        """Fill the free track slots of cameras ``cams`` with new corners of their ``imgs`` (``run`` 1: a new track).

        Shi-Tomasi corners, each camera's as ``cv2.goodFeaturesToTrack`` finds them in its
        image alone: the pixels whose response (the smaller eigenvalue of the 3 x 3
        gradient structure tensor, ``cv2.cornerMinEigenVal``) is a 3 x 3 maximum and above
        :data:`CORNER_QUALITY` of the camera's best in the ring searched, strongest first
        (ties: the later pixel), not within :data:`CORNER_DISTANCE_PX` of a live track.
        Slot k seeds in ring ``k % DETECTION_RINGS`` of the annulus (rings of equal image
        area): the strongest corners of an image cluster where the texture is finest, and
        an even spread over the radii is what eq. (14) needs (near points carry the
        translation, far ones the rotation).
        """
        cv2 = self.cv2
        free_all = self.run[cams] == 0
        if not free_all.any():
            return
        n, S = cams.size, self.size
        response = np.empty((n, S, S), np.float32)
        peak = np.empty((n, S, S), bool)
        for c in range(n):                                                 # OpenCV: one image at a time
            response[c] = cv2.cornerMinEigenVal(imgs[c], 3, ksize=3)
            peak[c] = response[c] == cv2.dilate(response[c], None)
        response, peak = response.reshape(n, S * S), peak.reshape(n, S * S)
        blocked = np.zeros((n, S * S), bool)
        i, k = np.nonzero(~free_all)
        if i.size:                                                         # not on top of a live track
            uv = np.rint(image_to_pixel(self.hist[self.head[cams[i]], cams[i], k], S)).astype(np.int64)
            d = int(np.ceil(CORNER_DISTANCE_PX))
            off = np.arange(-d, d + 1)
            cols = np.clip(uv[:, 0, None, None] + off[None, None, :], 0, S - 1)
            rows = np.clip(uv[:, 1, None, None] + off[None, :, None], 0, S - 1)
            blocked[i[:, None, None], rows * S + cols] = True
        slot_ring = np.arange(self.K) % DETECTION_RINGS
        for ring, pixels in enumerate(self._rings):
            free = free_all & (slot_ring == ring)[None, :]
            need = free.sum(1)
            if not need.any() or pixels.size == 0:                       # (a tiny image has empty rings)
                continue
            open_ = ~blocked[:, pixels]
            value = response[:, pixels]
            best = np.max(np.where(open_, value, 0.0), axis=1)
            cam, j = np.nonzero(open_ & peak[:, pixels] & (value > (best * CORNER_QUALITY)[:, None]))
            # each camera takes its strongest corners, as many as it has free slots in this ring
            order = np.lexsort((-j, -value[cam, j], cam))
            cam, j = cam[order], j[order]
            rank = np.arange(cam.size) - np.searchsorted(cam, cam)
            take = rank < need[cam]
            cam, flat, rank = cam[take], pixels[j[take]], rank[take]
            slot_order = np.argsort(~free, axis=1, kind="stable")          # this ring's free slots first
            slots = slot_order[cam, rank]
            g = cams[cam]
            corner = np.stack([flat % S, flat // S], -1).astype(np.float64)   # (column, row)
            self.hist[self.head[g], g, slots] = pixel_to_image(corner, S)
            self.run[g, slots] = 1


# ---------------------------------------------------------------------- the followed robot's pixel

PIXEL_ESTIMATES = ("centroid", "propagated", "marker")
"""How the image modes place the followed robot's pixel (:class:`FollowedPixelFilter`)."""
PIXEL_TIME_CONSTANT = 0.5
"""Seconds over which the propagated pixel is pulled to the group's centroid (chosen on seed 0 of the
V-formation, first 120 s: 0.25 / 0.5 / 1 / 2 s gave rms errors 4.2 / 4.1 / 4.2 / 4.9e-3 for follower 0)."""
MARKER_TIME_CONSTANT = 0.25
"""Seconds over which the propagated pixel is pulled to the marker's measured centre."""
MARKER_WINDOW = 3
"""Half-side [pixels] of the window ``cv2.cornerSubPix`` refines the marker's centre in (a 7 x 7 window)."""
MARKER_GATE_PX = 2.0
"""The marker's centre is used when it lies within this many pixels of the propagated pixel ..."""
MARKER_CENTROID_GATE_PX = 2.5
"""... and of the group's centroid (else the refinement slid to another saddle: the centroid is used)."""


class FollowedPixelFilter:
    """The followed robot's pixel, propagated by its group's flow and corrected slowly: ``(B, 2)`` per step.

    The pipeline's pixel is the mean of the followed robot's group of tracks. A robot
    5 x 16 pixels across holds 7-17 corners spread over its whole image, and the set
    that the group averages changes from step to step (a corner is usable after m
    frames, and is dropped when its forward-backward check fails), so the mean
    jumps by a pixel while the robot moves by a tenth. Here the pixel follows the
    group's motion and only drifts to the measurement:

        x_t = x_pred + (dt / T) (z_t - x_pred),    x_pred = x_{t-1} + dt f_t,

    ``f_t`` the group's mean newest flow (every usable track was tracked through
    the last frame, so this is the mean displacement of tracks present in both
    frames: adding or dropping a corner moves the estimate by dt / T of its pull on
    the centroid, not by all of it), ``z_t`` the measurement and T its time
    constant. ``estimate``:

    - ``"centroid"``: the pipeline's pixel, unfiltered (the paper's estimate);
    - ``"propagated"``: z = the group's centroid, T = :data:`PIXEL_TIME_CONSTANT`;
    - ``"marker"``: z = the centre of the robot's footprint target, the saddle where
      its four quadrants meet, measured in the image at sub-pixel precision
      (``cv2.cornerSubPix`` in a :data:`MARKER_WINDOW` window, from x_pred), T =
      :data:`MARKER_TIME_CONSTANT`; used when within :data:`MARKER_GATE_PX` of x_pred and
      :data:`MARKER_CENTROID_GATE_PX` of the centroid, else z = the centroid as in
      ``"propagated"``. Needs the ``"target"`` footprint (:mod:`omniform_env.vision.render`).

    While the pipeline has not found the robot (``valid`` 0) the pipeline's pixel (its
    dead reckoning) is passed on and the filter restarts from the centroid when the
    robot is found again; :meth:`reset` restarts the given cameras. :meth:`search_centre`
    gives the pipeline its next search centre (the filtered pixel; while lost, the target's
    centre near the dead-reckoned one).
    """

    def __init__(self, estimate: str, size: int, dt: float, batch: int = 1):
        if estimate not in PIXEL_ESTIMATES:
            raise ValueError(f"pixel estimate must be one of {PIXEL_ESTIMATES}, got {estimate!r}")
        self.estimate, self.size, self.dt = estimate, int(size), float(dt)
        self.cv2 = require("cv2", "vision") if estimate == "marker" else None
        self.time_constant = MARKER_TIME_CONSTANT if estimate == "marker" else PIXEL_TIME_CONSTANT
        self.pixel = np.zeros((int(batch), 2))
        self.ready = np.zeros(int(batch), dtype=bool)
        self.marker_used = np.zeros(int(batch), dtype=bool)

    def reset(self, rows=None) -> None:
        """Restart the cameras ``rows`` (``(B,)`` bool, all when None) from their next centroid."""
        self.ready[slice(None) if rows is None else np.asarray(rows, dtype=bool)] = False

    def update(self, centroid, flow, valid, images=None) -> np.ndarray:
        """Filter the pipeline's ``centroid, flow (B, 2)`` [image units, image units/s], ``valid (B,)``.

        ``images (B, size, size)`` uint8: the frames the flow was measured in (``"marker"`` only).
        Returns the pixel ``(B, 2)``.
        """
        z = np.asarray(centroid, dtype=np.float64)
        valid = np.asarray(valid, dtype=bool)
        if self.estimate == "centroid":
            return z.copy()
        pred = self.pixel + self.dt * np.asarray(flow, dtype=np.float64)
        gain = np.full(z.shape[0], self.dt / self.time_constant)
        self.marker_used = np.zeros(z.shape[0], dtype=bool)
        if self.estimate == "marker":
            if images is None:
                raise ValueError("the 'marker' pixel estimate needs the images")
            track = valid & self.ready
            marker = self.marker_centres(images, pred)
            px = 2.0 / self.size
            use = (track & (np.linalg.norm(marker - pred, axis=-1) < MARKER_GATE_PX * px)
                   & (np.linalg.norm(marker - z, axis=-1) < MARKER_CENTROID_GATE_PX * px))
            z = np.where(use[:, None], marker, z)
            gain = np.where(use, min(1.0, self.dt / MARKER_TIME_CONSTANT), self.dt / PIXEL_TIME_CONSTANT)
            self.marker_used = use
        filtered = pred + gain[:, None] * (z - pred)
        self.pixel = np.where((valid & self.ready)[:, None], filtered, np.asarray(centroid, dtype=np.float64))
        self.ready = valid.copy()
        return self.pixel.copy()

    def search_centre(self, prediction, valid, images=None) -> np.ndarray:
        """Where the pipeline should search for the robot next, ``(B, 2)``: its tracking state.

        Found (``valid``): the filtered pixel of the last :meth:`update`. Lost, with
        ``"marker"``: the target's centre found within :data:`MARKER_GATE_PX` of the
        pipeline's dead-reckoned ``prediction (B, 2)``, else the prediction (the robot is
        not declared found: the pipeline still needs its group for the flow).
        """
        pred = np.asarray(prediction, dtype=np.float64)
        valid = np.asarray(valid, dtype=bool)
        out = np.where(valid[:, None], self.pixel, pred)
        if self.estimate == "marker" and not valid.all():
            marker = self.marker_centres(images, pred)
            near = ~valid & (np.linalg.norm(marker - pred, axis=-1) < MARKER_GATE_PX * 2.0 / self.size)
            out = np.where(near[:, None], marker, out)
        return out

    def marker_centres(self, images, start) -> np.ndarray:
        """The footprint target's centre nearest ``start (B, 2)`` in each camera's image ``(B, size, size)``: ``(B,
        2)``.

        ``cv2.cornerSubPix`` (the saddle point where the image gradients are orthogonal to
        the lines to it) in a window of half-side :data:`MARKER_WINDOW`, in each camera's
        image. A start within a window of the image edge is returned unchanged.
        """
        cv2 = self.cv2
        imgs = np.asarray(images)
        S = self.size
        uv = image_to_pixel(np.asarray(start, dtype=np.float64), S)
        inside = np.all((uv > MARKER_WINDOW + 1) & (uv < S - MARKER_WINDOW - 2), -1)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.001)
        for c in np.flatnonzero(inside):                                   # OpenCV: one image at a time
            corner = uv[c].astype(np.float32).reshape(1, 1, 2)
            uv[c] = cv2.cornerSubPix(imgs[c], corner, (MARKER_WINDOW, MARKER_WINDOW), (-1, -1), crit).reshape(2)
        return np.where(inside[:, None], pixel_to_image(uv, S), start)
