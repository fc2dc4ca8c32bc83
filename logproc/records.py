"""The records that flow between readers, stages and writers.

Time fields are integer nanoseconds: ``stamp_ns`` is the message's ``header.stamp`` (sensor
time), ``log_time_ns`` the MCAP/bag ``log_time`` (recorder time). Poses are named by direction
(see :mod:`logproc.geometry`).
"""

from __future__ import annotations

import enum
import hashlib
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from logproc.geometry import Camera, FloatArray, Pose

__all__ = [
    "Camera",
    "Frame",
    "ImuSample",
    "LocalizationResult",
    "LocalizationStatus",
    "Pose",
    "PoseSample",
]

#: An image as logproc carries it: uint8, (H, W) for mono or (H, W, 3) RGB.
Image = NDArray[np.uint8]


@dataclass(frozen=True)
class Frame:
    """One camera frame, decoded.

    ``index`` counts the frames a reader yielded (after time-range and decimation), from 0.
    ``camera`` is the intrinsics valid at this frame, when known.
    """

    index: int
    stamp_ns: int
    log_time_ns: int
    topic: str
    frame_id: str
    image: Image
    camera: Camera | None = None

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    def content_digest(self) -> str:
        """A digest of the decoded image (shape and pixels): caches keyed by stamps check it,
        so that another recording with the same stamps is not served stale results."""
        digest = hashlib.blake2b(str(self.image.shape).encode(), digest_size=16)
        digest.update(np.ascontiguousarray(self.image).data)
        return digest.hexdigest()

    def rgb(self) -> Image:
        """(H, W, 3) uint8 RGB."""
        if self.image.ndim == 2:
            return np.repeat(self.image[:, :, None], 3, axis=2)
        return self.image

    def gray(self) -> Image:
        """(H, W) uint8, ITU-R 601 luma."""
        if self.image.ndim == 2:
            return self.image
        rgb = self.image.astype(np.float32)
        luma = 0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]
        return np.asarray(np.clip(luma + 0.5, 0, 255), dtype=np.uint8)


@dataclass(frozen=True)
class ImuSample:
    """One IMU message: body rates (rad/s) and specific force (m/s², gravity included)."""

    stamp_ns: int
    log_time_ns: int
    frame_id: str
    angular_velocity_xyz: FloatArray
    linear_acceleration_xyz: FloatArray
    orientation_quat_xyzw: FloatArray | None = None


@dataclass(frozen=True)
class PoseSample:
    """A pose at a time: ``parent_from_child`` (for camera poses, ``world_from_cam``)."""

    stamp_ns: int
    log_time_ns: int
    frame_id: str
    child_frame_id: str
    parent_from_child: Pose


class LocalizationStatus(enum.Enum):
    """How a mission frame got its pose (or did not)."""

    ANCHOR = "anchor"  # global matching against the map reached the inlier threshold
    TEMPORAL = "temporal"  # localized through anchors in its temporal window
    REFINED = "refined"  # registered by the test-time SfM refinement
    FAILED = "failed"  # no pose: never a borrowed one

    @property
    def code(self) -> int:
        """The integer written in the output message (see schemas/LocalizationResult.msg)."""
        return _STATUS_CODES[self]

    @staticmethod
    def from_code(code: int) -> LocalizationStatus:
        for status, value in _STATUS_CODES.items():
            if value == code:
                return status
        raise ValueError(f"unknown localization status code {code}")


_STATUS_CODES = {
    LocalizationStatus.FAILED: 0,
    LocalizationStatus.ANCHOR: 1,
    LocalizationStatus.TEMPORAL: 2,
    LocalizationStatus.REFINED: 3,
}


@dataclass(frozen=True)
class LocalizationResult:
    """The outcome for one mission frame.

    ``world_from_cam`` is None exactly when ``status`` is FAILED.
    """

    frame_index: int
    stamp_ns: int
    log_time_ns: int
    status: LocalizationStatus
    num_inliers: int
    num_matches: int
    stage: str
    world_from_cam: Pose | None = None
    camera_frame_id: str = "camera"
    extra: dict[str, float] = field(default_factory=dict)
    #: covariance of ``world_from_cam``, 36 values row-major in ROS ``PoseWithCovariance``
    #: order (x, y, z in the map frame, then rotations about its x, y, z axes); None: unknown
    covariance: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        failed = self.status is LocalizationStatus.FAILED
        if failed != (self.world_from_cam is None):
            raise ValueError("a failed result has no pose, every other result has one")
