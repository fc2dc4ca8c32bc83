"""Poses judged against the mission's IMU. Gravity fixes a camera's roll and pitch, so a pose
whose "up" leans away from the IMU's is wrong whatever its inliers say (a repetitive floor
matched from a wrong height and tilt gives a consistent, confident, wrong registration). The
gyro fixes the rotation between frames, so a pose turned against the poses around it (a
turned copy of the right place: a tile grid turned by 90 or 180 deg) is outvoted by them."""

from __future__ import annotations

import bisect
from collections.abc import Sequence

import numpy as np

from logproc.geometry import FloatArray, angle_between_deg
from logproc.localization.imu import ImuAtFrames
from logproc.localization.state import FrameState, judged_frames


def tilt_deg(state: FrameState, up_cam: FloatArray, world_up: FloatArray) -> float:
    """Angle (degrees) between the map's up ``world_up`` (3,) seen from the pose of ``state``
    and the IMU's up ``up_cam`` (3,, camera axes)."""
    assert state.cam_from_world is not None
    return angle_between_deg(state.cam_from_world.rotation @ world_up, up_cam)


def judged_ups(imu: ImuAtFrames, min_span_s: float) -> list[FloatArray | None]:
    """The IMU's up at each frame where its window held at least ``min_span_s`` seconds of
    samples, else None (too short a span leaves the vehicle's accelerations in)."""
    return [u if span >= min_span_s else None for u, span in zip(imu.up, imu.up_span_s, strict=True)]


def anchors_up(
    states: Sequence[FrameState],
    ups_cam: Sequence[FloatArray | None],
    normal: FloatArray,
    radius_deg: float,
    max_slope_deg: float,
    max_anchors: int = 500,
) -> FloatArray | None:
    """The map's up (3,) as the anchors see it through the IMU: each anchor with an IMU up
    ``ups_cam[i]`` (3,, camera axes) puts the world's up at ``world_from_cam @ up``; the
    largest group that agrees within ``radius_deg`` and lies within ``max_slope_deg`` of the
    ground plane's ``normal`` (3,) gives its mean (a rough or sloping ground's plane is not
    level; a wrong group of anchors leans far from it). None when no group lies that close.
    At most ``max_anchors``, evenly spread, are grouped."""
    seen = [states[i].cam_from_world.rotation.T @ ups_cam[i] for i in judged_frames(states, anchors_only=True, where=ups_cam)]  # type: ignore[union-attr, operator]
    if not seen:
        return None
    step = max(1, -(-len(seen) // max_anchors))
    g = np.asarray(seen[::step], dtype=np.float64)
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    together = g @ g.T >= np.cos(np.radians(radius_deg))  # (n, n)
    best: tuple[int, float, FloatArray] | None = None
    for members in together:
        mean = g[members].sum(axis=0)
        mean /= np.linalg.norm(mean)
        slope = angle_between_deg(mean, normal)
        if slope <= max_slope_deg and (best is None or (int(members.sum()), -slope) > best[:2]):
            best = (int(members.sum()), -slope, mean)
    return None if best is None else best[2]


def tilted_poses(
    states: Sequence[FrameState],
    ups_cam: Sequence[FloatArray | None],
    world_up: FloatArray,
    max_tilt_deg: float,
    *,
    anchors_only: bool,
) -> list[int]:
    """Indices of the localized frames (only anchors with ``anchors_only``) whose pose leans
    more than ``max_tilt_deg`` from the IMU's up ``ups_cam[i]`` (3,, camera axes; None: no
    IMU there, not judged); ``world_up`` (3,) the map's up."""
    return [
        i for i in judged_frames(states, anchors_only=anchors_only, where=ups_cam)
        if tilt_deg(states[i], ups_cam[i], world_up) > max_tilt_deg  # type: ignore[arg-type]
    ]


def gyro_outliers(
    states: Sequence[FrameState],
    attitudes: Sequence[FloatArray | None],
    max_deg: float,
    reach: int,
    *,
    anchors_only: bool,
) -> list[int]:
    """Indices of the localized frames (only anchors with ``anchors_only``) whose rotation the
    gyro contradicts: ``attitudes[i]`` (3, 3) start_from_cam from the gyro (None: not judged).
    Two poses within ``reach`` frames agree when the rotation between them is within
    ``max_deg`` of the gyro's; the pose that disagrees with the most more than it agrees with
    is dropped, then the next, until every pose left agrees with at least as many as it
    disagrees with (itself counted)."""
    judged = judged_frames(states, anchors_only=anchors_only, where=attitudes)  # ascending
    # world_from_start: the same for every right pose, up to the gyro's drift
    starts = {i: states[i].cam_from_world.rotation.T @ attitudes[i].T for i in judged}  # type: ignore[union-attr]
    cos_max = np.cos(np.radians(max_deg))
    near = {i: judged[bisect.bisect_left(judged, i - reach) : bisect.bisect_right(judged, i + reach)] for i in judged}
    agree = {i: {j for j in near[i] if (np.trace(starts[i].T @ starts[j]) - 1.0) / 2.0 >= cos_max} for i in judged}
    margins = {i: 2 * len(agree[i]) - len(near[i]) for i in judged}  # agreeing minus disagreeing
    dropped: list[int] = []
    while margins:
        worst = min(margins, key=lambda i: (margins[i], i))
        if margins[worst] >= 0:
            break
        del margins[worst]
        dropped.append(worst)
        for j in near[worst]:
            if j in margins:
                margins[j] -= 1 if worst in agree[j] else -1
    return sorted(dropped)
