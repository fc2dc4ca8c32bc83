"""Tracks from pairwise matches and their triangulation with the camera poses held fixed.

All of it is vectorised over tracks: a map of a few thousand frames triangulates in seconds.
Pixels are OpenCV convention; rays and points are in the world (map) frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from logproc.geometry import Camera, FloatArray, Pose, skew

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
