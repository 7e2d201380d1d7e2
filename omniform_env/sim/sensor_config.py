"""The sensor block of a scenario: one declaration of every parameter, its default, unit and meaning.

:class:`SensorConfig` declares each parameter once (default and description in
the field); :data:`SENSOR_DEFAULTS` is derived from it for documentation and
validation. Pixels are 1 / ``resolution`` of the image diameter (the horizon).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

__all__ = ["SensorConfig", "SENSOR_DEFAULTS", "FLAGS", "PIXEL_ESTIMATE_NAMES", "ROW_ORDER_NAMES", "NAMED_SETTINGS",
           "UPPER_BOUNDS", "point_size"]


@dataclass(frozen=True)
class SensorConfig:
    """Validated sensor parameters; build one with :meth:`from_dict` (see :data:`SENSOR_DEFAULTS`)."""

    resolution: int = field(default=512, metadata={"doc":
        "pixels across the image of the horizon circle; 1 px = 2 / resolution"})
    quantization_px: float = field(default=0.125, metadata={"doc":
        "tracked positions are rounded to this step [px] (0: off)"})
    pixel_noise_px: float = field(default=0.1, metadata={"doc":
        "std of tracked position noise per frame and axis [px]"})
    flow_noise: float = field(default=0.0, metadata={"doc":
        "extra std added to each flow component [image units / s]"})
    outlier_fraction: float = field(default=0.01, metadata={"doc":
        "probability that a measurement is a mismatch"})
    outlier_px: float = field(default=5.0, metadata={"doc": "std of a mismatch's position error [px]"})
    dropout: float = field(default=0.01, metadata={"doc":
        "probability per frame that a track is lost (re-acquired next frame, new track)"})
    window: int = field(default=5, metadata={"doc": "frames m of flow per track (eq. 3)"})
    texture_density: float = field(default=1.0, metadata={"doc": "floor features per square mirror height"})
    max_range: float = field(default=12.0, metadata={"doc":
        "floor features are generated up to this ground distance [mirror heights]"})
    robot_points: int = field(default=16, metadata={"doc": "trackable points on each robot's footprint"})
    body_height: float = field(default=1.0, metadata={"doc":
        "robot body height hiding the floor behind it [mirror heights]"})
    max_features: int = field(default=256, metadata={"doc":
        "K: tracked points reported per follower (features mode)"})
    row_order: int = field(default=0, metadata={"doc":
        "what a row of the sensor's output is: tracks (0) a track slot, kept by a track while it lives, a new "
        "track taking a random free row and a lost track's row zeroed; shuffled (1) the K points in a new "
        "random order every step, valid rows first"})
    gate: float = field(default=0.05, metadata={"doc":
        "image distance within which the followed robot is searched around its prediction"})
    min_group_size: int = field(default=3, metadata={"doc": "fewest points that make a robot"})
    n_hypotheses: int = field(default=64, metadata={"doc":
        "random pairs tried by the static-ground consensus"})
    image_size: int = field(default=128, metadata={"doc":
        "pixels per side of the rendered image of the image mode and the render insets"})
    image_frames: int = field(default=2, metadata={"doc":
        "frames in an image observation: 1 (the current) or 2 (the current and the previous, as channels)"})
    image_header: int = field(default=1, metadata={"doc":
        "1: the image observation is a Dict of image and the 8-number header; 0: the image Box alone"})
    flow_image_size: int = field(default=512, metadata={"doc":
        "pixels per side of the images the image_segmented mode computes optical flow on"})
    image_pixel_estimate: int = field(default=2, metadata={"doc":
        "the image_segmented mode's pixel of the followed robot: centroid (0) the group's centroid (the "
        "paper's), flow (1) propagated by the group's flow and pulled to the centroid, target (2) pulled to the "
        "footprint target's centre measured in the image (omniform_env.perception.flow.FollowedPixelFilter)"})
    image_flow_noise: int = field(default=1, metadata={"doc":
        "1: the image_segmented mode's consensus is handed the tracker's calibrated flow noise "
        "(omniform_env.perception.flow.CALIBRATED_FLOW_NOISE_PX); 0: it estimates the noise per step"})
    compiled_pipeline: int = field(default=1, metadata={"doc":
        "1 (default): the perception pipeline (segmented modes, features adapter) runs compiled where the "
        "backend is (numba; the same estimates as NumPy's to rounding, not bit for bit); 0: NumPy on any backend"})

    @classmethod
    def from_dict(cls, sensor: dict | None) -> SensorConfig:
        """Build from a ``sensor`` block; unknown keys and bad values raise ``ValueError`` naming the key.

        Flags (:data:`FLAGS`) take YAML booleans or 0 / 1; the enumerations (:data:`NAMED_SETTINGS`:
        ``image_pixel_estimate``, ``row_order``) take a name or its number; sizes are bounded by
        :data:`UPPER_BOUNDS`.
        The values are stored as numbers (flags 0 / 1), the spelling a saved config keeps.

        >>> cfg = SensorConfig.from_dict({"compiled_pipeline": False, "image_pixel_estimate": "centroid",
        ...                               "row_order": "shuffled"})
        >>> cfg.compiled_pipeline, cfg.image_pixel_estimate, cfg.row_order
        (0, 0, 1)
        """
        if sensor is not None and not isinstance(sensor, dict):
            raise ValueError(f"sensor must be a mapping, got {sensor!r}")
        sensor = dict(sensor or {})
        unknown = sorted(set(sensor) - set(SENSOR_DEFAULTS))
        if unknown:
            raise ValueError(f"unknown key sensor.{unknown[0]} (allowed: {', '.join(SENSOR_DEFAULTS)})")
        out = {}
        for key, (default, _) in SENSOR_DEFAULTS.items():
            value = _typed(key, sensor.get(key, default))
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"sensor.{key} must be a finite number, got {value!r}")
            if isinstance(default, int):
                if int(value) != value:
                    raise ValueError(f"sensor.{key} must be an integer, got {value!r}")
                value = int(value)
            else:
                value = float(value)
            out[key] = value
        positive = ("resolution", "window", "texture_density", "max_range", "robot_points",
                    "max_features", "gate", "min_group_size", "n_hypotheses", "image_size", "flow_image_size")
        for key in positive:
            if out[key] <= 0:
                raise ValueError(f"sensor.{key} must be > 0, got {out[key]!r}")
        for key in ("quantization_px", "pixel_noise_px", "flow_noise", "outlier_px", "body_height"):
            if out[key] < 0:
                raise ValueError(f"sensor.{key} must be >= 0, got {out[key]!r}")
        for key in ("image_size", "flow_image_size"):
            if out[key] < 16:
                raise ValueError(f"sensor.{key} must be >= 16 pixels, got {out[key]!r}")
        for key, (bound, why) in UPPER_BOUNDS.items():
            if out[key] > bound:
                raise ValueError(f"sensor.{key} must be <= {bound} ({why}), got {out[key]!r}")
        for key in NAMED_SETTINGS:
            if out[key] not in range(len(NAMED_SETTINGS[key])):
                raise ValueError(_not_a_name(key, out[key]))
        if out["image_frames"] not in (1, 2):
            raise ValueError(f"sensor.image_frames must be 1 or 2, got {out['image_frames']!r}")
        for key in FLAGS:
            if out[key] not in (0, 1):
                raise ValueError(f"sensor.{key} must be 0 or 1 (or true or false), got {out[key]!r}")
        for key in ("outlier_fraction", "dropout"):
            if not 0.0 <= out[key] < 1.0:
                raise ValueError(f"sensor.{key} must be in [0, 1), got {out[key]!r}")
        return cls(**out)

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def pixel(self) -> float:
        """One pixel in image units."""
        return 2.0 / self.resolution


FLAGS = ("image_header", "compiled_pipeline", "image_flow_noise")
"""The on/off settings: YAML booleans or 0 / 1."""

PIXEL_ESTIMATE_NAMES = ("centroid", "flow", "target")
"""``sensor.image_pixel_estimate`` by name, in the order of its numbers 0, 1, 2."""

ROW_ORDER_NAMES = ("tracks", "shuffled")
"""``sensor.row_order`` by name, in the order of its numbers 0, 1 (see :class:`~omniform_env.vision.FeatureSensor`)."""

NAMED_SETTINGS: dict[str, tuple[str, ...]] = {"image_pixel_estimate": PIXEL_ESTIMATE_NAMES,
                                              "row_order": ROW_ORDER_NAMES}
"""The enumerations: key -> its names, name i spelling number i."""

UPPER_BOUNDS: dict[str, tuple[float, str]] = {
    "window": (64, "frames of flow per track, 3.2 s at dt = 0.05; the sensor keeps window + 1 frames per point"),
    "texture_density": (100.0, "floor features per square mirror height, one per 0.1 x 0.1 cell: already about "
                               "28,000 floor points in view of a camera with r_max 0.9"),
    "robot_points": (1024, "points on one robot's footprint"),
    "max_features": (16384, "tracked points reported per follower, 64 times the default; 16384 points of "
                            "2 + 2 window + 1 numbers are 0.85 MB of observation per follower at window 5"),
    "n_hypotheses": (4096, "random pairs per camera and step of the static-ground consensus"),
    "image_size": (1024, "pixels per side of an image observation or inset, 8 times the default"),
    "flow_image_size": (4096, "pixels per side of the images optical flow is computed on, 8 times the default"),
}
"""name -> (largest value, why): the sizes beyond which a setting asks for more than the sensor can mean."""


def _not_a_name(key: str, value) -> str:
    """The error of an enumeration ``sensor.key`` given ``value``: its names and numbers."""
    names = NAMED_SETTINGS[key]
    return (f"sensor.{key} must be one of {', '.join(names)} (or {', '.join(map(str, range(len(names))))}), "
            f"got {value!r}")


def _typed(key: str, value):
    """``value`` of ``sensor.key`` spelled as a number: a flag's bool as 0 / 1, an enumeration's name as its index."""
    if key in FLAGS and isinstance(value, bool):
        return int(value)
    if key in NAMED_SETTINGS and isinstance(value, str):
        if value not in NAMED_SETTINGS[key]:
            raise ValueError(_not_a_name(key, value))
        return NAMED_SETTINGS[key].index(value)
    return value


SENSOR_DEFAULTS: dict[str, tuple] = {f.name: (f.default, f.metadata["doc"]) for f in fields(SensorConfig)}
"""name -> (default, description), derived from :class:`SensorConfig`'s fields."""


def point_size(config: SensorConfig) -> int:
    """Numbers per tracked point in the sensor's output: pixel (2), m flows (2m), valid (1)."""
    return 2 + 2 * config.window + 1
