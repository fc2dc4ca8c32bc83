from __future__ import annotations

import numpy as np

from logproc.geometry import Camera, Pose, exp_so3
from logproc.mapping.triangulation import (
    build_tracks,
    fundamental_from_poses,
    sampson_error_px,
    triangulate_tracks,
)

CAM = Camera(640, 480, 500.0, 500.0, 319.5, 239.5)


def look_down_pose(x: float, yaw: float = 0.0) -> Pose:
    """world_from_cam of a camera at (x, 0, 3) looking down -z (world z up)."""
    down = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])
    return Pose(exp_so3(np.array([0, 0, yaw])) @ down, [x, 0.0, 3.0])


def make_views(rng: np.random.Generator, n_points: int = 200) -> tuple:
    points = np.c_[rng.uniform(-1, 1, (n_points, 2)), rng.uniform(-0.3, 0.3, n_points)]
    poses = [look_down_pose(-0.5), look_down_pose(0.0, 0.1), look_down_pose(0.5, -0.1)]
    kps = []
    for p in poses:
        uv, z = CAM.project(p.inverse(), points)
        assert (z > 0).all()
        kps.append(uv)
    return points, poses, kps


def test_tracks_and_triangulation_recover_points() -> None:
    rng = np.random.default_rng(0)
    points, poses, kps = make_views(rng)
    n = len(points)
    ids = np.arange(n)
    # image 0-1 and 1-2 matches; one wrong match in 0-1, one keypoint seen twice in a track
    m01 = np.c_[ids, ids]
    m01[5, 1] = 6
    m12 = np.c_[ids, ids]
    tracks = build_tracks([n, n, n], [(0, 1), (1, 2)], [m01, m12])
    tri = triangulate_tracks(tracks, kps, [CAM] * 3, poses, max_reprojection_error_px=1.0)
    assert tri.mean_reprojection_error < 1e-6
    # every surviving point is the true point of its last view's keypoint (views 1 and 2
    # agree on indices; the corrupted 0 -> 1 link is dropped by its reprojection error)
    for t in range(len(tri.points_xyz)):
        sel = tri.tracks.track == t
        last = np.argmax(tri.tracks.image[sel])
        truth = points[tri.tracks.keypoint[sel][last]]
        assert np.linalg.norm(tri.points_xyz[t] - truth) < 1e-6
    assert len(tri.points_xyz) >= n - 3


def test_noisy_observations_filtered_by_error() -> None:
    rng = np.random.default_rng(1)
    points, poses, kps = make_views(rng)
    noisy = [k + rng.normal(0, 0.3, k.shape) for k in kps]
    noisy[2][:20] += 30.0  # outlier observations in view 2
    n = len(points)
    ids = np.arange(n)
    tracks = build_tracks([n] * 3, [(0, 1), (1, 2)], [np.c_[ids, ids], np.c_[ids, ids]])
    tri = triangulate_tracks(tracks, noisy, [CAM] * 3, poses, max_reprojection_error_px=2.0)
    assert tri.errors_px.max() <= 2.0
    # the corrupted view-2 observations were dropped; the tracks survive on views 0 and 1
    img2 = tri.tracks.image == 2
    assert not np.isin(tri.tracks.keypoint[img2], np.arange(20)).any()
    assert len(tri.points_xyz) == n
    true = points[tri.tracks.keypoint[tri.tracks.image == 0]]
    assert np.median(np.linalg.norm(tri.points_xyz - true, axis=1)) < 0.01


def test_small_angle_tracks_removed() -> None:
    rng = np.random.default_rng(2)
    points = np.c_[rng.uniform(-1, 1, (50, 2)), np.zeros(50)]
    poses = [look_down_pose(0.0), look_down_pose(0.001)]
    kps = [CAM.project(p.inverse(), points)[0] for p in poses]
    ids = np.arange(50)
    tracks = build_tracks([50, 50], [(0, 1)], [np.c_[ids, ids]])
    tri = triangulate_tracks(tracks, kps, [CAM] * 2, poses, min_triangulation_angle_deg=1.0)
    assert len(tri.points_xyz) == 0


def test_sampson_error_zero_for_true_matches() -> None:
    rng = np.random.default_rng(3)
    _, poses, kps = make_views(rng)
    F = fundamental_from_poses(CAM, poses[0], CAM, poses[1])
    assert sampson_error_px(F, kps[0], kps[1]).max() < 1e-6
    shifted = kps[1] + np.array([0.0, 5.0])
    assert np.median(sampson_error_px(F, kps[0], shifted)) > 1.0
