"""Absolute pose from 2D-3D correspondences: PnP + LO-RANSAC + refinement (pycolmap).

Pixels are in the OpenCV convention here; the shift into COLMAP's convention happens inside
(see :func:`logproc.geometry.colmap_from_opencv_pixels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from logproc.geometry import Camera, FloatArray, Pose, colmap_from_opencv_pixels, exp_so3, log_so3


@dataclass(frozen=True)
class Correspondences:
    """2D-3D links of one query frame.

    ``keypoint_idx`` (M,) indexes the query's keypoints, ``points_xy`` (M, 2) their pixels,
    ``points_xyz`` (M, 3) world points, ``point_ids`` (M,) their ids (map point ids >= 0,
    mission points < 0, see refine). A keypoint may appear with several points.
    """

    keypoint_idx: NDArray[np.int64]
    points_xy: FloatArray
    points_xyz: FloatArray
    point_ids: NDArray[np.int64]

    @staticmethod
    def empty() -> Correspondences:
        return Correspondences(
            np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0, np.int64)
        )

    def __len__(self) -> int:
        return len(self.keypoint_idx)

    @staticmethod
    def concat(parts: list[Correspondences]) -> Correspondences:
        parts = [p for p in parts if len(p)]
        if not parts:
            return Correspondences.empty()
        return Correspondences(
            np.concatenate([p.keypoint_idx for p in parts]),
            np.concatenate([p.points_xy for p in parts]),
            np.concatenate([p.points_xyz for p in parts]),
            np.concatenate([p.point_ids for p in parts]),
        )

    def unique_index(self) -> NDArray[np.int64]:
        """Sorted indices of the first occurrence of each (keypoint, point) pair."""
        if not len(self):
            return np.zeros(0, np.int64)
        _, first = np.unique(
            np.stack([self.keypoint_idx, self.point_ids], axis=1), axis=0, return_index=True
        )
        return np.sort(first).astype(np.int64)

    def unique(self) -> Correspondences:
        """Drop repeated (keypoint, point) pairs: a link seen through several frames counts once."""
        return self.select(self.unique_index())

    def select(self, idx: NDArray[np.int64] | NDArray[np.bool_]) -> Correspondences:
        return Correspondences(
            self.keypoint_idx[idx], self.points_xy[idx], self.points_xyz[idx], self.point_ids[idx]
        )


@dataclass(frozen=True)
class PoseEstimate:
    """A PnP result. ``num_inliers`` counts distinct query keypoints among the inliers."""

    cam_from_world: Pose
    num_inliers: int
    num_matches: int
    inliers: NDArray[np.bool_]  # (M,) over the correspondences given

    @property
    def world_from_cam(self) -> Pose:
        return self.cam_from_world.inverse()

    def inlier_links(self, corr: Correspondences) -> NDArray[np.int64]:
        """Indices into ``corr`` (the correspondences estimated on) of the inliers, the first
        one of each query keypoint."""
        inl = np.flatnonzero(self.inliers)
        _, first = np.unique(corr.keypoint_idx[inl], return_index=True)
        return inl[first]


def estimate_pose(
    corr: Correspondences,
    camera: Camera,
    *,
    max_error_px: float = 12.0,
    seed: int = 0,
    min_correspondences: int = 6,
) -> PoseEstimate | None:
    """PnP + LO-RANSAC + non-linear refinement; None when there are too few links or no model."""
    import pycolmap

    num_matches = len(np.unique(corr.keypoint_idx)) if len(corr) else 0
    if len(corr) < min_correspondences:
        return None
    options = pycolmap.AbsolutePoseEstimationOptions()
    options.ransac.max_error = max_error_px
    options.ransac.random_seed = seed
    options.ransac.min_inlier_ratio = 0.01
    refinement = pycolmap.AbsolutePoseRefinementOptions()
    pixels = colmap_from_opencv_pixels(corr.points_xy)
    result = pycolmap.estimate_and_refine_absolute_pose(
        pixels, corr.points_xyz, camera.to_pycolmap(), options, refinement
    )
    if result is None:
        return None
    inliers = np.asarray(result["inlier_mask"], dtype=bool).reshape(-1)
    return PoseEstimate(
        cam_from_world=Pose.from_pycolmap(result["cam_from_world"]),
        num_inliers=len(np.unique(corr.keypoint_idx[inliers])),
        num_matches=num_matches,
        inliers=inliers,
    )


#: The Gauss-Newton covariance takes the map points as exact; their errors make the true
#: spread larger, by this factor (how it was chosen: benchmarks/RESULTS.md).
COVARIANCE_CALIBRATION = 2.2


def pose_covariance(
    camera: Camera, cam_from_world: Pose, points_xy: FloatArray, points_xyz: FloatArray, step: float = 1e-6,
    calibration: float = COVARIANCE_CALIBRATION,
) -> FloatArray | None:
    """Covariance (6, 6) of ``world_from_cam`` from the inlier links it rests on: ``points_xy``
    (K, 2) pixels, ``points_xyz`` (K, 3) world points. Order and convention of ROS
    ``PoseWithCovariance``: the camera centre x, y, z in the world frame (m), then small
    rotations about the world's x, y, z axes (rad). First order, Gauss-Newton:
    ``calibration * sigma^2 (J^T J)^-1`` with the links' own residual variance ``sigma^2``
    (``calibration`` 1: the map points taken as exact, a lower bound). None with fewer than 7
    links or a singular problem."""
    if len(points_xy) < 7:
        return None
    observed = camera.undistort_points(np.asarray(points_xy, dtype=np.float64))
    world_from_cam = cam_from_world.inverse()

    def residuals(delta: FloatArray) -> FloatArray:
        uv, _ = camera.project(pose_moved(world_from_cam, delta).inverse(), points_xyz)
        return np.asarray(uv - observed, dtype=np.float64).reshape(-1)

    base = residuals(np.zeros(6))
    jac = np.empty((len(base), 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = step
        jac[:, k] = (residuals(d) - residuals(-d)) / (2 * step)
    sigma2 = float(base @ base) / (len(base) - 6)
    try:
        cov = calibration * sigma2 * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return None
    cov = 0.5 * (cov + cov.T)
    return cov if np.all(np.isfinite(cov)) else None


def pose_moved(world_from_cam: Pose, delta: FloatArray) -> Pose:
    """``world_from_cam`` moved by ``delta`` (6,) in :func:`pose_covariance`'s order: the
    centre's change (m), then a world-frame rotation vector (rad); :func:`pose_difference`
    undoes it."""
    return Pose(exp_so3(delta[3:]) @ world_from_cam.rotation, world_from_cam.translation + delta[:3])


def pose_difference(pose: Pose, reference: Pose) -> FloatArray:
    """World_from_cam ``pose`` minus ``reference`` (6,) in :func:`pose_covariance`'s order:
    the centre's change (m), then the rotation's as a world-frame rotation vector (rad)."""
    return np.asarray(np.r_[pose.translation - reference.translation, log_so3(pose.rotation @ reference.rotation.T)], np.float64)


def mahalanobis2(pose: Pose, reference: Pose, covariance: FloatArray) -> float:
    """Squared Mahalanobis distance of world_from_cam ``pose`` from ``reference`` under
    ``covariance`` (6, 6) of :func:`pose_covariance`; infinite where it is singular."""
    delta = pose_difference(pose, reference)
    try:
        return float(delta @ np.linalg.solve(covariance, delta))
    except np.linalg.LinAlgError:
        return float("inf")
