"""The sensor block of a scenario: one declaration of every parameter, its default, unit and meaning.

:class:`SensorConfig` declares each parameter once (default and description in
the field); :data:`SENSOR_DEFAULTS` is derived from it for documentation and
validation. Pixels are 1 / ``resolution`` of the image diameter (the horizon).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

__all__ = ["SensorConfig", "SENSOR_DEFAULTS", "point_size"]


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
        "the image_segmented mode's pixel of the followed robot: 0 the group's centroid (the paper's), "
        "1 propagated by the group's flow and pulled to the centroid, 2 pulled to the footprint target's "
        "centre measured in the image (omniform_env.perception.flow.FollowedPixelFilter)"})
    image_flow_noise: int = field(default=1, metadata={"doc":
        "1: the image_segmented mode's consensus is handed the tracker's calibrated flow noise "
        "(omniform_env.perception.flow.CALIBRATED_FLOW_NOISE_PX); 0: it estimates the noise per step"})
    compiled_pipeline: int = field(default=1, metadata={"doc":
        "1 (default): the perception pipeline (segmented modes, features adapter) runs compiled where the "
        "backend is (numba; the same estimates as NumPy's to rounding, not bit for bit); 0: NumPy on any backend"})

    @classmethod
    def from_dict(cls, sensor: dict | None) -> "SensorConfig":
        """Build from a ``sensor`` block; unknown keys and bad values raise ``ValueError`` naming the key."""
        sensor = dict(sensor or {})
        unknown = sorted(set(sensor) - set(SENSOR_DEFAULTS))
        if unknown:
            raise ValueError(f"unknown key sensor.{unknown[0]} (allowed: {', '.join(SENSOR_DEFAULTS)})")
        out = {}
        for key, (default, _) in SENSOR_DEFAULTS.items():
            value = sensor.get(key, default)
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
        if out["image_pixel_estimate"] not in (0, 1, 2):
            raise ValueError(f"sensor.image_pixel_estimate must be 0, 1 or 2, got {out['image_pixel_estimate']!r}")
        if out["image_frames"] not in (1, 2):
            raise ValueError(f"sensor.image_frames must be 1 or 2, got {out['image_frames']!r}")
        for key in ("image_header", "compiled_pipeline", "image_flow_noise"):
            if out[key] not in (0, 1):
                raise ValueError(f"sensor.{key} must be 0 or 1, got {out[key]!r}")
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


SENSOR_DEFAULTS: dict[str, tuple] = {f.name: (f.default, f.metadata["doc"]) for f in fields(SensorConfig)}
"""name -> (default, description), derived from :class:`SensorConfig`'s fields."""


def point_size(config: SensorConfig) -> int:
    """Numbers per tracked point in the sensor's output: pixel (2), m flows (2m), valid (1)."""
    return 2 + 2 * config.window + 1
