"""What a simulation depends on: :class:`SynthConfig` (validated, with its derived values and
digest), the containers it can write and their topic names."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from logproc.errors import SynthError
from logproc.synth.environment import ENVIRONMENTS
from logproc.synth.imu import ImuNoise
from logproc.synth.scene import F64
from logproc.synth.terrain import TERRAINS

FORMATS = ("mcap-ros2", "mcap-protobuf", "bag1", "bag2")


MISSION_PATTERNS = ("loop", "reverse", "cross")


@dataclass(frozen=True)
class Topics:
    image: str
    camera_info: str
    imu: str = "/imu/data"
    gt_pose: str = "/gt/camera_pose"


#: topic names per container, as in the benchmark data (Foxglove names for protobuf).
TOPICS: dict[str, Topics] = {
    "mcap-ros2": Topics("/camera/image/compressed", "/camera/camera_info"),
    "mcap-protobuf": Topics("/camera/image", "/camera/calibration"),
    "bag1": Topics("/camera/image/compressed", "/camera/camera_info"),
    "bag2": Topics("/camera/image/compressed", "/camera/camera_info"),
}


@dataclass(frozen=True)
class SynthConfig:
    """Everything a simulation depends on (with the seed, it fixes every output byte).

    ``frames`` is per pass (map and mission each; ``mission_frames``, when given, the
    mission's: a longer ``loop`` circles the same block more times). ``strength`` None takes
    the environment's default (1). Altitudes are above the mean terrain (z = 0), headings in
    degrees from +x; the mission flies ``mission_heading_deg`` off the survey heading (XFeat is
    not rotation invariant: keep it under ~30 deg unless the features are). ``map_strength`` None uses
    ``strength`` for the map too. ``strength_variation`` > 0 makes the mission's strength vary
    smoothly over time (passing turbidity, dust, dimmer aisles): frame j gets
    ``strength * (1 + strength_variation * v_j)``, ``v`` seeded, smooth (~1 s), in [-1, 1].

    The ground: ``terrain`` names a builder of ``terrain.TERRAINS`` (None: the environment's
    own), ``relief`` scales its large-scale relief, ``boulders`` adds big rocks per m^2.
    ``texture`` is a photo or several (a mosaic, see ``terrain.build_scene``), laid at
    ``texture_m_per_px``, rectified to a top view when ``texture_oblique`` (the photos' hfov
    and pitch below the horizon, degrees) and cut to ``texture_crop`` (x0, y0, x1, y1 fractions).
    ``mission_pattern``: ``loop`` circles the surveyed block (legs along and across the
    lanes); ``reverse`` flies the survey's lanes backwards; ``cross`` flies lanes across
    them. The last two aim the mission's view (tilt) at the ground the survey looked at.
    ``survey_lanes`` fixes the survey's lane count (None: ~sqrt(frames / 12), 2 to 6).
    """

    env: str = "underwater"
    frames: int = 60
    width: int = 640
    height: int = 480
    seed: int = 0
    strength: float | None = None
    map_strength: float | None = None
    strength_variation: float = 0.0
    fmt: str = "mcap-ros2"
    texture: str | tuple[str, ...] | None = None
    rate_hz: float = 5.0
    imu_rate_hz: float = 100.0
    hfov_deg: float = 70.0
    jpeg_quality: int = 90
    speed_mps: float = 1.0
    map_altitude_m: float = 2.0
    mission_altitude_m: float = 2.6
    map_heading_deg: float = 0.0
    mission_heading_deg: float = 15.0
    map_tilt_deg: float = 0.0
    mission_tilt_deg: float = 12.0
    imu_noise: ImuNoise = field(default_factory=ImuNoise)
    terrain: str | None = None
    relief: float = 1.0
    boulders: float = 0.0
    texture_m_per_px: float | None = None
    texture_crop: tuple[float, float, float, float] | None = None
    texture_oblique: tuple[float, float] | None = None
    mission_pattern: str = "loop"
    survey_lanes: int | None = None
    mission_frames: int | None = None

    def validate(self) -> None:
        if self.env not in ENVIRONMENTS:
            raise SynthError(f"unknown environment {self.env!r}", hint=f"use one of {', '.join(ENVIRONMENTS)}")
        if self.fmt not in FORMATS:
            raise SynthError(f"unknown format {self.fmt!r}", hint=f"use one of {', '.join(FORMATS)}")
        if self.frames < 2 or self.resolved_mission_frames < 2:
            raise SynthError(f"need at least 2 frames per pass, got {min(self.frames, self.resolved_mission_frames)}")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise SynthError(f"image size {self.width}x{self.height} out of range", hint="use e.g. 640x480")
        if not 5.0 <= self.rate_hz <= 20.0:
            raise SynthError(f"camera rate {self.rate_hz} Hz outside 5-20 Hz")
        if not 50.0 <= self.imu_rate_hz <= 1000.0:
            raise SynthError(f"IMU rate {self.imu_rate_hz} Hz outside 50-1000 Hz")
        for name in ("strength", "map_strength"):
            value = getattr(self, name)
            if value is not None and not (0.0 <= value <= 5.0):
                raise SynthError(f"{name} {value} outside 0-5")
        if not 0.0 <= self.strength_variation <= 1.0:
            raise SynthError(f"strength_variation {self.strength_variation} outside 0-1")
        if min(self.map_altitude_m, self.mission_altitude_m) < 0.8:
            raise SynthError("altitudes must be at least 0.8 m (the terrain has 0.5 m rocks)")
        if not 1 <= self.jpeg_quality <= 100:
            raise SynthError(f"jpeg quality {self.jpeg_quality} outside 1-100")
        for photo in self.textures:
            if not Path(photo).is_file():
                raise SynthError("texture image not found", path=photo, hint="give an existing image file")
        if self.terrain is not None and self.terrain not in TERRAINS:
            raise SynthError(f"unknown terrain {self.terrain!r}", hint=f"use one of {', '.join(TERRAINS)}")
        if not 0.0 <= self.relief <= 5.0:
            raise SynthError(f"relief {self.relief} outside 0-5")
        if not 0.0 <= self.boulders <= 2.0:
            raise SynthError(f"boulders {self.boulders} per m^2 outside 0-2")
        if self.texture_m_per_px is not None and not 1e-4 <= self.texture_m_per_px <= 0.1:
            raise SynthError(f"texture_m_per_px {self.texture_m_per_px} outside 0.0001-0.1")
        if self.texture_crop is not None:
            x0, y0, x1, y1 = self.texture_crop
            if not (0.0 <= x0 < x1 <= 1.0 and 0.0 <= y0 < y1 <= 1.0):
                raise SynthError(f"texture_crop {list(self.texture_crop)} is not 0 <= x0 < x1 <= 1, 0 <= y0 < y1 <= 1")
        if self.texture_oblique is not None:
            hfov, pitch = self.texture_oblique
            if not (10.0 <= hfov <= 150.0 and 5.0 <= pitch <= 90.0):
                raise SynthError(f"texture_oblique {list(self.texture_oblique)}: hfov 10-150 deg, pitch 5-90 deg")
        if self.survey_lanes is not None and not 2 <= self.survey_lanes <= 8:
            raise SynthError(f"survey_lanes {self.survey_lanes} outside 2-8")
        if self.mission_pattern not in MISSION_PATTERNS:
            raise SynthError(f"unknown mission pattern {self.mission_pattern!r}", hint=f"use one of {', '.join(MISSION_PATTERNS)}")

    @property
    def textures(self) -> tuple[str, ...]:
        """The texture photos (none, one or several)."""
        if self.texture is None:
            return ()
        return (self.texture,) if isinstance(self.texture, str) else tuple(self.texture)

    @property
    def resolved_terrain(self) -> str:
        return ENVIRONMENTS[self.env].terrain if self.terrain is None else self.terrain

    @property
    def resolved_strength(self) -> float:
        return ENVIRONMENTS[self.env].default_strength if self.strength is None else float(self.strength)

    @property
    def resolved_map_strength(self) -> float:
        return self.resolved_strength if self.map_strength is None else float(self.map_strength)

    @property
    def resolved_mission_frames(self) -> int:
        return self.frames if self.mission_frames is None else int(self.mission_frames)

    def mission_strengths(self) -> F64:
        """Strength (mission frames,) of each mission frame (constant unless ``strength_variation``)."""
        base = self.resolved_strength
        m = self.resolved_mission_frames
        if self.strength_variation <= 0:
            return np.full(m, base)
        rng = np.random.default_rng([self.seed, 0x5E7])
        pad = 16
        raw = rng.standard_normal(m + 2 * pad)
        sigma = max(self.rate_hz, 1.0)  # about a second of frames
        taps = np.arange(-3 * int(sigma), 3 * int(sigma) + 1)
        kernel = np.exp(-0.5 * (taps / sigma) ** 2)
        smooth = np.convolve(raw, kernel / kernel.sum(), mode="same")[pad : pad + m]
        v = smooth / max(float(np.abs(smooth).max()), 1e-12)
        return np.clip(base * (1.0 + self.strength_variation * v), 0.0, 5.0)

    @property
    def ext(self) -> str:
        return {"mcap-ros2": ".mcap", "mcap-protobuf": ".mcap", "bag1": ".bag", "bag2": ""}[self.fmt]

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        if out["mission_frames"] is None:  # as before the key existed: the digests of earlier renders hold
            del out["mission_frames"]
        return out

    @staticmethod
    def from_dict(data: dict[str, Any]) -> SynthConfig:
        known = {f.name for f in dataclasses.fields(SynthConfig)}
        unknown = set(data) - known
        if unknown:
            raise SynthError(f"unknown config keys {sorted(unknown)}")
        values = dict(data)
        if isinstance(values.get("imu_noise"), dict):
            values["imu_noise"] = ImuNoise(**values["imu_noise"])
        for key in ("texture", "texture_crop", "texture_oblique"):  # JSON lists back to the tuples they were
            if isinstance(values.get(key), list):
                values[key] = tuple(values[key])
        return SynthConfig(**values)

    def digest(self) -> str:
        text = json.dumps(self.as_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]
