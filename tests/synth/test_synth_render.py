"""Rendered frames agree with the ground truth: depth maps reproject, SIFT matches triangulate
with the GT poses to sub-pixel reprojection error, and the points lie on the known terrain."""

from __future__ import annotations

import cv2
import numpy as np

from logproc.geometry import Pose
from logproc.synth import Scene, SynthPlan, render_frame
from logproc.synth.render import render


def test_depth_maps_of_two_frames_agree(small_plan: SynthPlan, small_scene: Scene) -> None:
    cam = small_plan.camera
    pose_a, pose_b = small_plan.map_traj.pose(1.0), small_plan.map_traj.pose(1.2)
    a, b = render(small_scene, cam, pose_a), render(small_scene, cam, pose_b)
    assert a.hit.all() and b.hit.all()
    # Points seen in A, projected into B: their depth there equals B's depth map (visible
    # points) or lies behind it (occluded) — never in front.
    pts = a.points.reshape(-1, 3)[::7]
    uv, z = cam.project(pose_b.inverse(), pts)
    inside = (uv[:, 0] > 1) & (uv[:, 1] > 1) & (uv[:, 0] < cam.width - 2) & (uv[:, 1] < cam.height - 2)
    assert inside.sum() > 1000
    uv, z = uv[inside], z[inside]
    map_x = uv[:, 0].astype(np.float32).reshape(-1, 1)
    map_y = uv[:, 1].astype(np.float32).reshape(-1, 1)
    zb = cv2.remap(b.depth.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR).ravel()
    visible = np.abs(zb - z) < 0.01
    assert visible.mean() > 0.97
    assert np.median(np.abs(zb - z)[visible]) < 2e-4
    # Near depth edges interpolation mixes surfaces: compare with the nearest of the 4 pixels.
    u0, v0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    near = np.min([b.depth[v0 + dv, u0 + du] for du in (0, 1) for dv in (0, 1)], axis=0)
    assert (z - near > -0.002).all()


def test_surface_points_are_on_the_terrain(small_plan: SynthPlan, small_scene: Scene) -> None:
    out = render(small_scene, small_plan.camera, small_plan.mission_traj.pose(0.6))
    pts = out.points[out.hit]
    np.testing.assert_allclose(pts[:, 2], small_scene.height_at(pts[:, :2]), atol=1e-9)
    # The depth is the z of the point in the camera frame.
    cam_pts = small_plan.mission_traj.pose(0.6).inverse().transform(pts)
    np.testing.assert_allclose(cam_pts[:, 2], out.depth[out.hit], rtol=1e-9)


def test_coarse_start_changes_nothing(small_plan: SynthPlan, small_scene: Scene) -> None:
    pose = small_plan.mission_traj.pose(2.0)
    fast = render(small_scene, small_plan.camera, pose)
    full = render(small_scene, small_plan.camera, pose, coarse=1)
    np.testing.assert_allclose(fast.depth, full.depth, atol=1e-9)


def _triangulate(
    img_a: np.ndarray, img_b: np.ndarray, pose_a: Pose, pose_b: Pose, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """SIFT + ratio test, triangulated with the GT poses: points (N, 3), reprojection errors (N,)."""
    sift = cv2.SIFT_create(nfeatures=1500)
    ka, da = sift.detectAndCompute(cv2.cvtColor(img_a, cv2.COLOR_RGB2GRAY), None)
    kb, db = sift.detectAndCompute(cv2.cvtColor(img_b, cv2.COLOR_RGB2GRAY), None)
    pairs = cv2.BFMatcher().knnMatch(da, db, k=2)
    good = [m for m, n in pairs if m.distance < 0.7 * n.distance]
    pa = np.float64([ka[m.queryIdx].pt for m in good])
    pb = np.float64([kb[m.trainIdx].pt for m in good])
    ca, cb = pose_a.inverse(), pose_b.inverse()
    Pa = K @ np.hstack([ca.rotation, ca.translation[:, None]])
    Pb = K @ np.hstack([cb.rotation, cb.translation[:, None]])
    X = cv2.triangulatePoints(Pa, Pb, pa.T, pb.T)
    X = (X[:3] / X[3]).T
    err = []
    for P, p in ((Pa, pa), (Pb, pb)):
        proj = (P @ np.hstack([X, np.ones((len(X), 1))]).T).T
        err.append(np.linalg.norm(proj[:, :2] / proj[:, 2:] - p, axis=1))
    return X, np.maximum(err[0], err[1])


def test_sift_matches_triangulate_subpixel_with_gt(small_plan: SynthPlan, small_scene: Scene) -> None:
    cam = small_plan.camera
    ta, tb = float(small_plan.map_times_s[4]), float(small_plan.map_times_s[5])
    img_a = render_frame(small_scene, small_plan, small_plan.map_traj, ta, 4, 1, 0.0)
    img_b = render_frame(small_scene, small_plan, small_plan.map_traj, tb, 5, 1, 0.0)
    X, err = _triangulate(img_a, img_b, small_plan.map_traj.pose(ta), small_plan.map_traj.pose(tb), cam.K)
    assert len(err) > 80
    assert np.median(err) < 0.3
    assert (err < 1.0).mean() > 0.9
    good = err < 1.0
    gap = np.abs(X[good, 2] - small_scene.height_at(X[good, :2]))
    assert np.median(gap) < 0.005  # metres: the points lie on the known terrain
