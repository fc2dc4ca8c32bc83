"""Poses judged against the mission's IMU: gravity fixes a camera's roll and pitch, so a pose
whose "up" leans away from the IMU's is wrong whatever its inliers say (a repetitive floor
matched from a wrong height and tilt gives a consistent, confident, wrong registration)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from logproc.geometry import FloatArray
from logproc.localization.state import FrameState
from logproc.records import LocalizationStatus


def tilt_deg(state: FrameState, up_cam: FloatArray, world_up: FloatArray) -> float:
    """Angle (degrees) between the map's up ``world_up`` (3,) seen from the pose of ``state``
    and the IMU's up ``up_cam`` (3,, camera axes)."""
    assert state.cam_from_world is not None
    seen = state.cam_from_world.rotation @ world_up
    return float(np.degrees(np.arccos(np.clip(seen @ up_cam / np.linalg.norm(seen), -1.0, 1.0))))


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
    out = []
    for i, (state, up) in enumerate(zip(states, ups_cam, strict=True)):
        if up is None or not state.localized or (anchors_only and state.status is not LocalizationStatus.ANCHOR):
            continue
        if tilt_deg(state, up, world_up) > max_tilt_deg:
            out.append(i)
    return out
