"""How much of what a mission frame sees the survey saw: the overlap check of a simulation.

A mission frame's ground points (a grid of its pixels, ray cast on the exact terrain) count
as covered when at least one map frame sees them: in front of it, inside its image, and not
hidden by terrain between the two (the map camera's ray to the point hits the point first).
"""

from __future__ import annotations

import numpy as np

from logproc.geometry import Camera, Pose
from logproc.synth.scene import F64, BoolArray, Scene

#: a map camera's ray to a point may stop this far short (as a share of the distance) and
#: still count as reaching it: the ray caster's tolerance.
_REACH = 1.0 - 2e-3


def pixel_grid(camera: Camera, cols: int, rows: int) -> F64:
    """Camera-frame directions (cols * rows, 3), z = 1, of a regular grid of pixels."""
    us = (np.arange(cols) + 0.5) * camera.width / cols - 0.5
    vs = (np.arange(rows) + 0.5) * camera.height / rows - 0.5
    uu, vv = np.meshgrid(us, vs)
    return np.column_stack([(uu.ravel() - camera.cx) / camera.fx, (vv.ravel() - camera.cy) / camera.fy, np.ones(uu.size)])


def ground_points(scene: Scene, pose: Pose, directions_cam: F64) -> tuple[F64, BoolArray]:
    """World points (N, 3) the rays of a camera at ``pose`` hit, and the hit mask (N,)."""
    d = directions_cam @ pose.rotation.T
    return scene.surface_points(pose.translation, d)


def seen_by(scene: Scene, camera: Camera, pose: Pose, points: F64) -> BoolArray:
    """Which world points (N, 3) the camera at ``pose`` sees (in front, in the image, unoccluded)."""
    rel = points - pose.translation
    p_cam = rel @ pose.rotation
    z = p_cam[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = camera.fx * p_cam[:, 0] / z + camera.cx
        v = camera.fy * p_cam[:, 1] / z + camera.cy
    inside = np.isfinite(points).all(axis=1) & (z > 1e-6)
    inside &= (u >= -0.5) & (u <= camera.width - 0.5) & (v >= -0.5) & (v <= camera.height - 0.5)
    out = np.zeros(len(points), dtype=bool)
    if inside.any():
        t, hit = scene.surface_point(pose.translation, rel[inside])
        out[inside] = hit & (t >= _REACH)
    return out


def mission_coverage(
    scene: Scene, camera: Camera, map_poses: list[Pose], mission_poses: list[Pose], *, cols: int = 16, rows: int = 12
) -> F64:
    """Per mission frame: the share (0-1) of its ground points that some map frame sees."""
    dirs = pixel_grid(camera, cols, rows)
    out = np.zeros(len(mission_poses))
    for k, pose in enumerate(mission_poses):
        points, hit = ground_points(scene, pose, dirs)
        if not hit.any():
            continue
        seen = np.zeros(len(points), dtype=bool)
        for map_pose in map_poses:
            todo = hit & ~seen
            if not todo.any():
                break
            idx = np.flatnonzero(todo)
            seen[idx] = seen_by(scene, camera, map_pose, points[idx])
        out[k] = float(seen[hit].sum()) / float(hit.sum())
    return out
