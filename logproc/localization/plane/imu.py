"""What the IMU says at each frame: gravity direction and gyro attitude, one pass."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from logproc.geometry import (
    FloatArray,
    Pose,
    exp_so3,
)
from logproc.records import ImuSample

Image = NDArray[np.uint8]


@dataclass(frozen=True)
class ImuAtFrames:
    """What the IMU says at each frame stamp, in the camera's axes (the IMU's vectors turned by
    ``cam_from_imu``'s rotation, see :func:`imu_at_frames`):
    ``up`` (3,) the mean specific force within a window around the stamp, normalised (the "up"
    direction); ``attitude`` (3, 3) the gyro integrated from the first sample, start_from_body
    (relative rotations between frames: ``attitude[j].T @ attitude[i]``). None where no sample."""

    up: list[FloatArray | None]
    attitude: list[FloatArray | None]

    @staticmethod
    def none(num_frames: int) -> ImuAtFrames:
        return ImuAtFrames([None] * num_frames, [None] * num_frames)


def imu_at_frames(
    stamps_ns: Sequence[int],
    samples: Iterable[ImuSample],
    half_window_ns: int = 250_000_000,
    cam_from_imu: Pose | None = None,
) -> ImuAtFrames:
    """Stream the IMU samples (time order) once: memory grows with the frames, not the rate.

    ``cam_from_imu`` (default identity: the IMU's axes taken as the camera's) turns each
    sample's specific force and angular rate into the camera frame (its rotation only: the
    lever arm does not change either for a rigid body's gravity direction and attitude).
    """
    rot = np.eye(3) if cam_from_imu is None else cam_from_imu.rotation
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    sorted_stamps = stamps[order]
    sums = np.zeros((len(stamps), 3))
    counts = np.zeros(len(stamps), dtype=np.int64)
    attitude: list[FloatArray | None] = [None] * len(stamps)
    rotation = np.eye(3)
    last: ImuSample | None = None
    next_frame = 0  # index into order: the next frame stamp the integration reaches
    for sample in samples:
        lo = int(np.searchsorted(sorted_stamps, sample.stamp_ns - half_window_ns))
        hi = int(np.searchsorted(sorted_stamps, sample.stamp_ns + half_window_ns, side="right"))
        if hi > lo:
            sums[order[lo:hi]] += rot @ np.asarray(sample.linear_acceleration_xyz, dtype=np.float64)
            counts[order[lo:hi]] += 1
        if last is not None:
            rate = rot @ np.asarray(last.angular_velocity_xyz, dtype=np.float64)
            while next_frame < len(order) and sorted_stamps[next_frame] <= sample.stamp_ns:
                dt = max(0, int(sorted_stamps[next_frame]) - last.stamp_ns) * 1e-9
                attitude[int(order[next_frame])] = rotation @ exp_so3(rate * dt)
                next_frame += 1
            rotation = rotation @ exp_so3(rate * (sample.stamp_ns - last.stamp_ns) * 1e-9)
        else:
            while next_frame < len(order) and sorted_stamps[next_frame] < sample.stamp_ns:
                next_frame += 1  # frames before the first sample get no attitude
        last = sample
    up: list[FloatArray | None] = []
    for total, n in zip(sums, counts, strict=True):
        norm = float(np.linalg.norm(total))
        up.append(total / norm if n and norm > 1e-9 else None)
    return ImuAtFrames(up, attitude)
