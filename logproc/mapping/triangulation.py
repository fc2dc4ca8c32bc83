"""Tracks from pairwise matches and their triangulation with the camera poses held fixed.

All of it is vectorised over tracks: a map of a few thousand frames triangulates in seconds.
Pixels are OpenCV convention; rays and points are in the world (map) frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from logproc.frontend.features import Features
from logproc.geometry import Camera, FloatArray, Pose, colmap_from_opencv_pixels, skew
from logproc.mapping.store import MapFrame, MapStatistics

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Tracks:
    """Observations grouped into tracks: observation o is keypoint ``keypoint[o]`` of image
    ``image[o]`` (indices into the frame list) and belongs to track ``track[o]`` (0..T-1)."""

    image: IntArray
    keypoint: IntArray
    track: IntArray

    @property
    def num_tracks(self) -> int:
        return int(self.track.max()) + 1 if len(self.track) else 0

    def select(self, keep: NDArray[np.bool_]) -> Tracks:
        """Keep some observations and renumber the tracks densely."""
        _, track = np.unique(self.track[keep], return_inverse=True)
        return Tracks(self.image[keep], self.keypoint[keep], track.astype(np.int64))


def build_tracks(
    num_keypoints: Sequence[int], pair_images: Sequence[tuple[int, int]], pair_matches: Sequence[IntArray]
) -> Tracks:
    """Connected components of the match graph; an image seen twice in one track is dropped
    from that track (an ambiguous observation), tracks shorter than 2 are removed.

    ``pair_matches[k]`` (M, 2) holds keypoint indices of images ``pair_images[k]``.
    """
    offsets = np.concatenate([[0], np.cumsum(num_keypoints)]).astype(np.int64)
    total = int(offsets[-1])
    rows, cols = [], []
    for (i, j), m in zip(pair_images, pair_matches, strict=True):
        if len(m):
            rows.append(offsets[i] + m[:, 0])
            cols.append(offsets[j] + m[:, 1])
    if not rows or total == 0:
        return Tracks(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(total, total))
    _, labels = connected_components(graph, directed=False)
    nodes = np.unique(np.concatenate([r, c]))
    image = np.searchsorted(offsets, nodes, side="right") - 1
    keypoint = nodes - offsets[image]
    track = labels[nodes].astype(np.int64)
    # An image observed twice in a track: those observations are ambiguous, drop them.
    key = track * (len(num_keypoints) + 1) + image
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    keep = counts[inverse] == 1
    tracks = Tracks(image.astype(np.int64), keypoint.astype(np.int64), track)
    tracks = tracks.select(keep)
    return _drop_short(tracks, 2)


def _drop_short(tracks: Tracks, min_length: int) -> Tracks:
    if not len(tracks.track):
        return tracks
    lengths = np.bincount(tracks.track)
    return tracks.select(lengths[tracks.track] >= min_length)


@dataclass(frozen=True)
class Triangulated:
    """Triangulated tracks: ``points_xyz`` (T, 3) and the kept observations."""

    tracks: Tracks
    points_xyz: FloatArray
    errors_px: FloatArray  # (O,) reprojection error per kept observation

    @property
    def mean_reprojection_error(self) -> float:
        return float(self.errors_px.mean()) if len(self.errors_px) else 0.0


def fundamental_from_poses(
    cam_i: Camera, world_from_cam_i: Pose, cam_j: Camera, world_from_cam_j: Pose
) -> FloatArray:
    """F (3, 3) with ``x_j^T F x_i = 0`` for undistorted pixels of images i and j."""
    j_from_i = world_from_cam_j.inverse() @ world_from_cam_i
    essential = skew(j_from_i.translation) @ j_from_i.rotation
    return np.asarray(np.linalg.inv(cam_j.K).T @ essential @ np.linalg.inv(cam_i.K))


def sampson_error_px(F: FloatArray, xy_i: FloatArray, xy_j: FloatArray) -> FloatArray:
    """Sampson distance (pixels) of correspondences (M, 2) under F (3, 3)."""
    hi = np.c_[xy_i, np.ones(len(xy_i))]
    hj = np.c_[xy_j, np.ones(len(xy_j))]
    fx = hi @ F.T  # (M, 3) epipolar lines in j
    ftx = hj @ F  # lines in i
    num = np.einsum("ij,ij->i", hj, fx) ** 2
    den = fx[:, 0] ** 2 + fx[:, 1] ** 2 + ftx[:, 0] ** 2 + ftx[:, 1] ** 2
    return np.asarray(np.sqrt(num / np.maximum(den, 1e-12)))


def triangulate_tracks(
    tracks: Tracks,
    keypoints_xy: Sequence[FloatArray],
    cameras: Sequence[Camera],
    world_from_cams: Sequence[Pose],
    *,
    max_reprojection_error_px: float = 4.0,
    min_triangulation_angle_deg: float = 1.5,
    min_track_length: int = 2,
    iterations: int = 4,
) -> Triangulated:
    """Least-squares ray intersection per track; the worst observation above the reprojection
    error or behind its camera is dropped and the track re-solved (``iterations`` rounds); then
    tracks shorter than ``min_track_length`` or whose rays meet at less than the minimum
    angle are removed. ``keypoints_xy[i]`` (N_i, 2) are the raw pixels of image i."""
    n_obs = len(tracks.track)
    if n_obs == 0:
        return Triangulated(tracks, np.zeros((0, 3)), np.zeros(0))
    xy = np.zeros((n_obs, 2))
    for i in np.unique(tracks.image):
        sel = tracks.image == i
        xy[sel] = cameras[i].undistort_points(keypoints_xy[i][tracks.keypoint[sel]])
    intr = np.array([[c.fx, c.fy, c.cx, c.cy] for c in cameras])[tracks.image]
    rot_wc = np.stack([p.rotation for p in world_from_cams])[tracks.image]  # (O, 3, 3)
    centres = np.stack([p.translation for p in world_from_cams])[tracks.image]  # (O, 3)
    bearing = np.stack(
        [(xy[:, 0] - intr[:, 2]) / intr[:, 0], (xy[:, 1] - intr[:, 3]) / intr[:, 1], np.ones(n_obs)],
        axis=1,
    )
    rays = np.einsum("oij,oj->oi", rot_wc, bearing)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    num_tracks = tracks.num_tracks
    alive = np.ones(n_obs, bool)
    points = np.zeros((num_tracks, 3))
    errors = np.zeros(n_obs)
    for _ in range(max(1, iterations)):
        points = _intersect_rays(tracks.track, rays, centres, alive, num_tracks)
        errors, depth = _reprojection(points[tracks.track], xy, intr, rot_wc, centres)
        # Drop only each track's worst observation per round: one outlier pulls the
        # least-squares point and would make the good observations look bad too.
        bad = alive & ((errors > max_reprojection_error_px) | (depth <= 0))
        score = np.where(bad, np.where(np.isfinite(errors), errors, 1e18), -1.0)
        worst = np.full(num_tracks, -1.0)
        np.maximum.at(worst, tracks.track, score)
        ok = alive & ~(bad & (score == worst[tracks.track]))
        lengths = np.bincount(tracks.track[ok], minlength=num_tracks)
        ok &= lengths[tracks.track] >= min_track_length
        if np.array_equal(ok, alive):
            break
        alive = ok
    # The last solve may have used observations that fail now: keep only consistent ones.
    alive &= (errors <= max_reprojection_error_px) & (depth > 0)
    to_point = points[tracks.track] - centres
    to_point /= np.maximum(np.linalg.norm(to_point, axis=1, keepdims=True), 1e-12)
    angle = _max_angle_deg(tracks.track, to_point, alive, num_tracks)
    lengths = np.bincount(tracks.track[alive], minlength=num_tracks)
    good = (angle >= min_triangulation_angle_deg) & (lengths >= min_track_length)
    alive &= good[tracks.track]
    kept_ids = np.unique(tracks.track[alive])
    return Triangulated(tracks.select(alive), points[kept_ids], errors[alive])


def _intersect_rays(
    track: IntArray, rays: FloatArray, centres: FloatArray, alive: NDArray[np.bool_], num_tracks: int
) -> FloatArray:
    """Point (T, 3) closest to the alive rays of each track (least squares)."""
    proj = np.eye(3)[None] - rays[:, :, None] * rays[:, None, :]  # (O, 3, 3)
    proj = proj * alive[:, None, None]
    a = np.zeros((num_tracks, 3, 3))
    b = np.zeros((num_tracks, 3))
    np.add.at(a, track, proj)
    np.add.at(b, track, np.einsum("oij,oj->oi", proj, centres))
    # Degenerate tracks (parallel rays, no alive rays) get a tiny ridge; they fail the angle test.
    a += np.eye(3)[None] * 1e-12
    return np.asarray(np.linalg.solve(a, b[:, :, None])[:, :, 0])


def _reprojection(
    points: FloatArray, xy: FloatArray, intr: FloatArray, rot_wc: FloatArray, centres: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Per observation: pixel error (O,) and depth (O,) of its track's point."""
    p_cam = np.einsum("oji,oj->oi", rot_wc, points - centres)  # R_wc^T (X - C)
    z = p_cam[:, 2]
    safe = np.where(np.abs(z) > 1e-12, z, 1e-12)
    u = intr[:, 0] * p_cam[:, 0] / safe + intr[:, 2]
    v = intr[:, 1] * p_cam[:, 1] / safe + intr[:, 3]
    err = np.hypot(u - xy[:, 0], v - xy[:, 1])
    return np.where(z > 0, err, np.inf), z


def _max_angle_deg(
    track: IntArray, to_point: FloatArray, alive: NDArray[np.bool_], num_tracks: int
) -> FloatArray:
    """Per track, twice the largest angle between an alive ray and the mean ray: the largest
    pairwise triangulation angle without forming pairs (exact for two views, at most twice
    the truth for longer tracks)."""
    mean = np.zeros((num_tracks, 3))
    np.add.at(mean, track[alive], to_point[alive])
    mean /= np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-12)
    cos = np.clip(np.einsum("oi,oi->o", to_point, mean[track]), -1.0, 1.0)
    ang = np.where(alive, np.degrees(np.arccos(cos)), 0.0)
    out = np.zeros(num_tracks)
    np.maximum.at(out, track, ang)
    return 2.0 * out


# --- the map's reconstruction -------------------------------------------------------------


def to_reconstruction(
    frames: Sequence[MapFrame],
    features: Sequence[Features],
    tri: Triangulated,
    colors: NDArray[np.uint8],
) -> Any:
    """A ``pycolmap.Reconstruction`` of the map (one camera per distinct intrinsics)."""
    import pycolmap

    rec = pycolmap.Reconstruction()
    camera_ids: dict[Camera, int] = {}
    for frame in frames:
        if frame.camera not in camera_ids:
            camera_ids[frame.camera] = len(camera_ids) + 1
            rec.add_camera_with_trivial_rig(frame.camera.to_pycolmap(camera_ids[frame.camera]))
    for frame, feats in zip(frames, features, strict=True):
        image = pycolmap.Image(
            name=frame.image_name,
            keypoints=colmap_from_opencv_pixels(feats.keypoints.astype(np.float64)),
            camera_id=camera_ids[frame.camera],
            image_id=frame.image_id,
        )
        rec.add_image_with_trivial_frame(image, frame.world_from_cam.inverse().to_pycolmap())
    order = np.argsort(tri.tracks.track, kind="stable")
    track_sorted = tri.tracks.track[order]
    starts = np.searchsorted(track_sorted, np.arange(len(tri.points_xyz) + 1))
    for t in range(len(tri.points_xyz)):
        obs = order[starts[t] : starts[t + 1]]
        track = pycolmap.Track()
        for o in obs:
            track.add_element(frames[int(tri.tracks.image[o])].image_id, int(tri.tracks.keypoint[o]))
        rec.add_point3D(tri.points_xyz[t], track, colors[t])
    return rec


def point_index_from_reconstruction(
    rec: Any, frames: Sequence[MapFrame], features: Sequence[Features]
) -> tuple[list[IntArray], FloatArray, NDArray[np.uint8]]:
    """Per-keypoint point indices (dense 0..P-1) and the point arrays, from a reconstruction."""
    ids = sorted(rec.point3D_ids())
    dense = {pid: k for k, pid in enumerate(ids)}
    xyz = np.array([rec.point3D(pid).xyz for pid in ids]).reshape(-1, 3)
    rgb = np.array([rec.point3D(pid).color for pid in ids], dtype=np.uint8).reshape(-1, 3)
    index = []
    for frame, feats in zip(frames, features, strict=True):
        idx = np.full(len(feats), -1, np.int64)
        image = rec.image(frame.image_id)
        for k in image.get_observation_point2D_idxs():
            idx[k] = dense[image.point2D(k).point3D_id]
        index.append(idx)
    return index, xyz, rgb


def statistics(rec: Any, num_pairs: int = 0, num_verified: int = 0) -> MapStatistics:
    errors = np.array([rec.point3D(pid).error for pid in rec.point3D_ids()])
    per_frame = [rec.image(i).num_points3D for i in rec.reg_image_ids()]
    return MapStatistics(
        num_frames=rec.num_reg_images(),
        num_points=rec.num_points3D(),
        num_observations=int(rec.compute_num_observations()),
        mean_track_length=float(rec.compute_mean_track_length()) if rec.num_points3D() else 0.0,
        mean_reprojection_error_px=float(rec.compute_mean_reprojection_error()) if rec.num_points3D() else 0.0,
        median_reprojection_error_px=float(np.median(errors)) if len(errors) else 0.0,
        frames_with_points=int(sum(1 for n in per_frame if n > 0)),
        mean_points_per_frame=float(np.mean(per_frame)) if per_frame else 0.0,
        num_pairs=num_pairs,
        num_verified_matches=num_verified,
    )


def sample_colors(image: NDArray[np.uint8], keypoints: NDArray[np.float32]) -> NDArray[np.uint8]:
    """RGB (N, 3) at the nearest pixel of each keypoint (N, 2)."""
    h, w = image.shape[:2]
    x = np.clip(np.rint(keypoints[:, 0]).astype(int), 0, w - 1)
    y = np.clip(np.rint(keypoints[:, 1]).astype(int), 0, h - 1)
    px = image[y, x]
    if px.ndim == 1:
        px = np.repeat(px[:, None], 3, axis=1)
    return np.asarray(px, dtype=np.uint8)


def track_colors(tri: Triangulated, keypoint_colors: Sequence[NDArray[np.uint8]]) -> NDArray[np.uint8]:
    """Mean colour (T, 3) of each track's observations."""
    num = len(tri.points_xyz)
    acc = np.zeros((num, 3))
    cnt = np.zeros(num)
    for o in range(len(tri.tracks.track)):
        t = tri.tracks.track[o]
        acc[t] += keypoint_colors[int(tri.tracks.image[o])][int(tri.tracks.keypoint[o])]
        cnt[t] += 1
    return np.asarray(np.clip(acc / np.maximum(cnt, 1)[:, None], 0, 255), dtype=np.uint8)


def triangulate_map(
    frames: Sequence[MapFrame],
    features: Sequence[Features],
    pairs: Sequence[tuple[int, int]],
    matches: Sequence[IntArray],
    *,
    max_reprojection_error_px: float,
    min_triangulation_angle_deg: float,
    min_track_length: int,
) -> Triangulated:
    tracks = build_tracks([len(f) for f in features], pairs, matches)
    return triangulate_tracks(
        tracks,
        [f.keypoints.astype(np.float64) for f in features],
        [f.camera for f in frames],
        [f.world_from_cam for f in frames],
        max_reprojection_error_px=max_reprojection_error_px,
        min_triangulation_angle_deg=min_triangulation_angle_deg,
        min_track_length=min_track_length,
    )
