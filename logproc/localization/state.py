"""What localization carries per mission frame: its identity and its localization state.

Features are not held here: stages ask a :class:`FeatureSource` (an HDF5 cache with a small
LRU in front), so memory stays flat along a long mission.

``FrameState.variant`` says which rotation variant of the frame's features its
``link_keypoint`` indices refer to (see :mod:`logproc.localization.mission_features`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from logproc.frontend.features import Features
from logproc.geometry import Camera, Pose
from logproc.records import LocalizationResult, LocalizationStatus

IntArray = NDArray[np.int64]


class FeatureSource(Protocol):
    """Features of mission frame ``index`` for rotation ``variant`` (degrees); a frame has
    the upright variant and, where they were extracted, the rotated ones (``has``)."""

    def features(self, index: int, variant: int) -> Features: ...

    def has(self, index: int, variant: int) -> bool: ...


@dataclass(frozen=True)
class QueryFrame:
    """A mission frame as localization sees it (no pixels)."""

    index: int
    name: str
    stamp_ns: int
    log_time_ns: int
    frame_id: str
    camera: Camera


@dataclass
class FrameState:
    """Localization state of one mission frame.

    ``link_keypoint`` (K,) keypoints of variant ``variant`` with a 3-D point: ``link_point``
    (K,) indexes the map's points (>= 0) or the mission's own points (-1 - id, see refine);
    ``link_xyz`` (K, 3) their coordinates, ``link_xy`` (K, 2) the keypoints' pixels. ``map_support`` counts inliers per map frame.
    """

    status: LocalizationStatus = LocalizationStatus.FAILED
    stage: str = "none"
    cam_from_world: Pose | None = None
    num_inliers: int = 0
    num_matches: int = 0
    variant: int = 0
    link_keypoint: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    link_point: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    link_xyz: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    link_xy: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    map_support: dict[int, int] = field(default_factory=dict)
    #: best inlier count reached so far by a failed attempt (diagnostics only)
    best_failed_inliers: int = 0
    #: covariance (6, 6) of world_from_cam, ROS PoseWithCovariance order (None: not known)
    covariance: NDArray[np.float64] | None = None

    @property
    def localized(self) -> bool:
        return self.status is not LocalizationStatus.FAILED

    @property
    def link_depth(self) -> float:
        """Median distance (m) from the camera centre to the linked points (nan: no pose or
        no links)."""
        if self.cam_from_world is None or not len(self.link_xyz):
            return float("nan")
        centre = self.cam_from_world.inverse().translation
        return float(np.median(np.linalg.norm(self.link_xyz - centre, axis=1)))

    def to_result(self, frame: QueryFrame) -> LocalizationResult:
        pose = None if self.cam_from_world is None or not self.localized else self.cam_from_world.inverse()
        return LocalizationResult(
            frame_index=frame.index,
            stamp_ns=frame.stamp_ns,
            log_time_ns=frame.log_time_ns,
            status=self.status if pose is not None else LocalizationStatus.FAILED,
            num_inliers=self.num_inliers if pose is not None else self.best_failed_inliers,
            num_matches=self.num_matches,
            stage=self.stage,
            world_from_cam=pose,
            camera_frame_id=frame.frame_id,
            covariance=None if pose is None or self.covariance is None else tuple(self.covariance.reshape(-1).tolist()),
        )


def judged_frames(states: Sequence[FrameState], *, anchors_only: bool, where: Sequence[object | None] | None = None) -> list[int]:
    """Indices of the frames with a pose (``anchors_only``: anchors only) that a pose check
    judges; with ``where``, only those whose ``where[i]`` is not None (e.g. an IMU reading)."""
    return [
        i for i, s in enumerate(states)
        if s.localized and s.cam_from_world is not None
        and (not anchors_only or s.status is LocalizationStatus.ANCHOR)
        and (where is None or where[i] is not None)
    ]


def ranked_map_frames(support: Mapping[int, int]) -> list[int]:
    """Map frames by the inliers they gave (``map_support``), most first; ties by index."""
    return [j for j, _ in sorted(support.items(), key=lambda kv: (-kv[1], kv[0]))]
