"""Split IMU streams (RealSense: ``/camera/accel/sample`` and ``/camera/gyro/sample``, each a
``sensor_msgs/Imu`` with one half filled) merged into one: the gyro's stamps are the time base,
the accelerometer is interpolated linearly between its two samples around each gyro stamp."""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from logproc.records import ImuSample

_ACCEL_WORDS = ("accel", "acc", "accelerometer")
_GYRO_WORDS = ("gyro", "gyroscope")


def _words(topic: str) -> set[str]:
    return {w for w in topic.lower().replace("-", "_").replace("/", "_").split("_") if w}


def split_imu_pair(topics: Iterable[str]) -> tuple[str, str] | None:
    """``(accel_topic, gyro_topic)`` when the IMU topics are exactly one accelerometer and one
    gyro topic (named so: ``.../accel/...``, ``.../gyro/...``), else None."""
    names = sorted(set(topics))
    if len(names) != 2:
        return None
    accel = [t for t in names if _words(t) & set(_ACCEL_WORDS) and not _words(t) & set(_GYRO_WORDS)]
    gyro = [t for t in names if _words(t) & set(_GYRO_WORDS) and not _words(t) & set(_ACCEL_WORDS)]
    if len(accel) == 1 and len(gyro) == 1:
        return accel[0], gyro[0]
    return None


@dataclass
class MergeCounts:
    """Gyro samples without an accelerometer sample on both sides (before the first or after the
    last one): dropped, counted."""

    dropped_gyro: int = 0


def merge_split_imu(
    samples: Iterable[tuple[str, ImuSample]],
    counts: MergeCounts | None = None,
    *,
    hold_ns: int = 50_000_000,
    keep: int = 1024,
) -> Iterator[ImuSample]:
    """Merge ``(kind, sample)`` pairs, ``kind`` ``"gyro"`` or ``"accel"``, in arrival order,
    into gyro-stamped samples (gyro's angular velocity, frame and log_time; accel interpolated).

    A gyro sample before the first (after the last) accelerometer sample takes that sample's
    value when within ``hold_ns`` of it, else it is dropped and counted. Streams: at most
    ``keep`` recent accelerometer samples and the gyro samples waiting for the next
    accelerometer sample are held.
    """
    counts = counts if counts is not None else MergeCounts()
    accel_t: deque[int] = deque(maxlen=keep)
    accel_v: deque[np.ndarray] = deque(maxlen=keep)
    pending: deque[ImuSample] = deque()

    def at(stamp: int) -> np.ndarray | None:
        if not accel_t:
            return None
        if stamp < accel_t[0]:
            return accel_v[0] if accel_t[0] - stamp <= hold_ns else None
        if stamp > accel_t[-1]:
            return accel_v[-1] if stamp - accel_t[-1] <= hold_ns else None
        k = bisect.bisect_left(accel_t, stamp)
        if accel_t[k] == stamp:
            return accel_v[k]
        t0, t1 = accel_t[k - 1], accel_t[k]
        alpha = (stamp - t0) / (t1 - t0)
        return np.asarray((1.0 - alpha) * accel_v[k - 1] + alpha * accel_v[k], dtype=np.float64)

    def merged(gyro: ImuSample, accel: np.ndarray) -> ImuSample:
        return ImuSample(
            stamp_ns=gyro.stamp_ns,
            log_time_ns=gyro.log_time_ns,
            frame_id=gyro.frame_id,
            angular_velocity_xyz=np.asarray(gyro.angular_velocity_xyz, dtype=np.float64),
            linear_acceleration_xyz=accel,
            orientation_quat_xyzw=None,
        )

    for kind, sample in samples:
        if kind == "accel":
            if accel_t and sample.stamp_ns <= accel_t[-1]:
                continue  # out of order or duplicate: the interpolation needs rising stamps
            accel_t.append(sample.stamp_ns)
            accel_v.append(np.asarray(sample.linear_acceleration_xyz, dtype=np.float64))
            while pending and pending[0].stamp_ns <= sample.stamp_ns:
                gyro = pending.popleft()
                value = at(gyro.stamp_ns)
                if value is None:
                    counts.dropped_gyro += 1
                else:
                    yield merged(gyro, value)
            continue
        if accel_t and sample.stamp_ns <= accel_t[-1]:
            value = at(sample.stamp_ns)
            if value is None:
                counts.dropped_gyro += 1
            else:
                yield merged(sample, value)
        else:
            pending.append(sample)
    for gyro in pending:
        value = at(gyro.stamp_ns)
        if value is None:
            counts.dropped_gyro += 1
        else:
            yield merged(gyro, value)
