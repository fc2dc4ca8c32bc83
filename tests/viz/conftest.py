"""Fixtures for the viz tests: an in-memory mission, map and IMU (no ../shared, no viewer)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from logproc.geometry import Camera, Pose, exp_so3
from logproc.records import Frame, ImuSample, LocalizationResult, LocalizationStatus, PoseSample

T0 = 1_700_086_400_000_000_000  # mission log_time of frame 0 (ns)
DT = 200_000_000  # 5 Hz frames
CAM = Camera(64, 48, 50.0, 51.0, 31.5, 23.5)
# Status per frame: anchors, temporal, a refined one and two failures (one at the start).
STATUSES = (
    LocalizationStatus.FAILED,
    LocalizationStatus.ANCHOR,
    LocalizationStatus.ANCHOR,
    LocalizationStatus.TEMPORAL,
    LocalizationStatus.FAILED,
    LocalizationStatus.REFINED,
    LocalizationStatus.ANCHOR,
    LocalizationStatus.TEMPORAL,
)


@pytest.fixture(autouse=True)
def _rerun_strict() -> Iterator[None]:
    """Rerun only warns on bad input by default; the tests want it to raise."""
    import rerun as rr

    old = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(old)


@dataclass
class Mission:
    frames: list[Frame]
    results: list[LocalizationResult]
    gt: list[PoseSample]
    imu: list[ImuSample]
    keypoints: list[np.ndarray]
    inliers: list[np.ndarray]


def camera_pose(i: int) -> Pose:
    """world_from_cam of frame i: moving along +x over a z-up floor, looking down (-z)."""
    look_down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # RDF -> z down
    return Pose(exp_so3(np.array([0.0, 0.0, 0.4 * i])) @ look_down, np.array([0.1 * i, 0.02 * i, 1.5]))


def make_mission(num_imu: int = 97) -> Mission:
    rng = np.random.default_rng(7)
    frames: list[Frame] = []
    results: list[LocalizationResult] = []
    gt: list[PoseSample] = []
    keypoints: list[np.ndarray] = []
    inliers: list[np.ndarray] = []
    for i, status in enumerate(STATUSES):
        stamp = T0 + i * DT - 5_000_000  # header.stamp a little before log_time
        log_time = T0 + i * DT
        image = (rng.random((48, 64, 3)) * 255).astype(np.uint8)
        frames.append(Frame(i, stamp, log_time, "/camera/image/compressed", "camera", image, CAM))
        pose = camera_pose(i)
        failed = status is LocalizationStatus.FAILED
        results.append(
            LocalizationResult(
                frame_index=i,
                stamp_ns=stamp,
                log_time_ns=log_time,
                status=status,
                num_inliers=0 if failed else 40 + 5 * i,
                num_matches=10 + 10 * i,
                stage="global_match",
                world_from_cam=None if failed else pose,
            )
        )
        gt.append(PoseSample(stamp, log_time, "map", "camera", pose))
        kp = rng.random((20 + i, 2)) * [63, 47]
        keypoints.append(kp)
        inliers.append(kp[: 5 + i])
    imu = [
        ImuSample(
            T0 + k * 10_000_000,
            T0 + k * 10_000_000,
            "imu",
            np.array([0.01 * k, 0.0, -0.01 * k]),
            np.array([0.0, 0.1, 9.81 + 0.001 * k]),
        )
        for k in range(num_imu)
    ]
    return Mission(frames, results, gt, imu, keypoints, inliers)


@pytest.fixture
def mission() -> Mission:
    return make_mission()


def write_reconstruction(map_dir: Path, num_points: int = 50, num_images: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """A small COLMAP model in ``map_dir/reconstruction`` (z-up floor seen from above);
    returns the points (P, 3) and their colours (P, 3)."""
    import pycolmap

    rng = np.random.default_rng(3)
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(CAM.to_pycolmap(camera_id=1))
    for k in range(num_images):
        image = pycolmap.Image(name=f"map_{k:03d}.png", keypoints=np.zeros((0, 2)), camera_id=1, image_id=k + 1)
        rec.add_image_with_trivial_frame(image, camera_pose(k).inverse().to_pycolmap())
    points = np.column_stack([rng.uniform(-0.5, 1.5, num_points), rng.uniform(-0.5, 0.5, num_points), np.zeros(num_points)])
    colors = rng.integers(0, 256, (num_points, 3)).astype(np.uint8)
    for xyz, rgb in zip(points, colors, strict=True):
        rec.add_point3D(xyz, pycolmap.Track(), rgb)
    out = map_dir / "reconstruction"
    out.mkdir(parents=True)
    rec.write(str(out))
    return points, colors
