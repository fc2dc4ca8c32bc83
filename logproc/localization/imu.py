"""What the IMU says at each frame: gravity direction and gyro attitude, one pass."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from logproc.geometry import (
    FloatArray,
    Pose,
    exp_so3,
)
from logproc.records import ImuSample

if TYPE_CHECKING:
    from logproc.io.recording import Recording

@dataclass(frozen=True)
class ImuAtFrames:
    """What the IMU says at each frame stamp, in the camera's axes (the IMU's vectors turned by
    ``cam_from_imu``'s rotation, see :func:`imu_at_frames`):
    ``up`` (3,) the specific force averaged within a window around the stamp, each sample turned
    into the frame's axes by the gyro, normalised (the "up" direction); ``attitude`` (3, 3) the
    gyro integrated from the first sample, start_from_body (relative rotations between frames:
    ``attitude[j].T @ attitude[i]``). None where no sample. ``up_window_ns`` the stamps of the
    first and the last sample each frame's up averages ((0, 0): none). ``axes_known``: whether
    the IMU's axes in the camera's were known rather than assumed (see
    :meth:`~logproc.io.recording.Recording.imu_axes_known`)."""

    up: list[FloatArray | None]
    attitude: list[FloatArray | None]
    up_window_ns: list[tuple[int, int]]
    axes_known: bool = True

    @property
    def up_span_s(self) -> list[float]:
        """The seconds between the first and the last sample each frame's up averages (a short
        span averages less of the vehicle's accelerations out)."""
        return [(last - first) * 1e-9 for first, last in self.up_window_ns]

    @staticmethod
    def none(num_frames: int) -> ImuAtFrames:
        return ImuAtFrames([None] * num_frames, [None] * num_frames, [(0, 0)] * num_frames)


def imu_at_frames(
    stamps_ns: Sequence[int],
    samples: Iterable[ImuSample],
    half_window_ns: int = 4_000_000_000,
    cam_from_imu: Pose | None = None,
) -> ImuAtFrames:
    """Stream the IMU samples (time order) once: memory grows with the frames, not the rate.

    A frame's up averages the specific force over ``half_window_ns`` either side, each sample
    turned into the start's axes by the gyro and back into the frame's: the vehicle's
    accelerations average out while its turns do not blur gravity. ``cam_from_imu`` (default
    identity: the IMU's axes taken as the camera's) turns each sample's specific force and
    angular rate into the camera frame (its rotation only: the lever arm does not change either
    for a rigid body's gravity direction and attitude).
    """
    rot = np.eye(3) if cam_from_imu is None else cam_from_imu.rotation
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    sorted_stamps = stamps[order]
    sums = np.zeros((len(stamps), 3))  # in the start's axes
    counts = np.zeros(len(stamps), dtype=np.int64)
    first_ns = np.zeros(len(stamps), dtype=np.int64)
    last_ns = np.zeros(len(stamps), dtype=np.int64)
    attitude: list[FloatArray | None] = [None] * len(stamps)
    rotation = np.eye(3)  # start_from_body at the current sample
    last: ImuSample | None = None
    next_frame = 0  # index into order: the next frame stamp the integration reaches
    for sample in samples:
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
        lo = int(np.searchsorted(sorted_stamps, sample.stamp_ns - half_window_ns))
        hi = int(np.searchsorted(sorted_stamps, sample.stamp_ns + half_window_ns, side="right"))
        if hi > lo:
            sums[order[lo:hi]] += rotation @ (rot @ np.asarray(sample.linear_acceleration_xyz, dtype=np.float64))
            fresh = order[lo:hi][counts[order[lo:hi]] == 0]
            first_ns[fresh] = sample.stamp_ns
            last_ns[order[lo:hi]] = sample.stamp_ns
            counts[order[lo:hi]] += 1
        last = sample
    up: list[FloatArray | None] = []
    for total, n, at in zip(sums, counts, attitude, strict=True):
        local = at.T @ total if at is not None else total
        norm = float(np.linalg.norm(local))
        up.append(local / norm if n and at is not None and norm > 1e-9 else None)
    return ImuAtFrames(up, attitude, [(int(a), int(b)) for a, b in zip(first_ns, last_ns, strict=True)])


def mission_imu(stamps_ns: Sequence[int], rec: Recording, up_window_s: float) -> ImuAtFrames:
    """The IMU at each frame stamp of the mission ``rec`` in the camera's axes (one streaming
    pass; the IMU's rotation from the recording's TF or ``--imu-extrinsic``); all None where
    the mission has no IMU."""
    if rec.detected().imu is None:
        return ImuAtFrames.none(len(stamps_ns))
    at = imu_at_frames(stamps_ns, rec.imu(), int(up_window_s * 1e9), cam_from_imu=rec.cam_from_imu())
    return dataclasses.replace(at, axes_known=rec.imu_axes_known())
