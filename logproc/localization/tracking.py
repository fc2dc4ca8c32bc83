"""Tracking: localize a mission frame from where the frames before it put it, no retrieval.

Missions are sequences. Once frames are localized, the next pose is predicted (constant
velocity of the last two localized frames) and the frame is matched against the few map
frames that see what the prediction sees, instead of the retrieved ones:

* ``matcher`` (the default): the image matcher against the map frames that supported the
  previous frame (then the ones nearest the prediction), one at a time until one gives a pose;
* ``projection``: the map points of the map frames nearest the prediction are projected into
  the frame and each keypoint is matched by descriptor to the points near it (2D-3D directly,
  no image matcher: an order of magnitude cheaper, and only as good as the prediction).

PnP + RANSAC gives the pose, which must pass the anchors' guards (``s`` inliers, the
inlier-ratio guard) and stay near the prediction; a frame that does not track goes to global
matching.

Pixels: projections ignore distortion, so they are compared with the keypoints undistorted
(same K); PnP gets the keypoints as they are, with the camera's distortion.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from logproc.frontend.features import Features
from logproc.frontend.matching import Matcher
from logproc.geometry import Camera, FloatArray, Pose, rotation_error_deg
from logproc.localization.config import GlobalMatchConfig, TrackingConfig
from logproc.localization.global_match import (
    match_map_frames,
    merged_links,
    passes_ratio_guard,
    state_from_estimate,
)
from logproc.localization.pose_estimation import Correspondences, PoseEstimate, estimate_pose
from logproc.localization.state import FrameState, QueryFrame, ranked_map_frames
from logproc.mapping.store import Map
from logproc.records import LocalizationStatus

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class MapPoints:
    """What tracking needs of the map, computed once: a unit descriptor per 3-D point (the
    normalised mean of its observations' descriptors), ``descriptors`` (P, D), and the points
    each map frame sees, ``frame_points[j]`` (P_j,)."""

    descriptors: NDArray[np.float32]
    frame_points: list[IntArray]
    centres_xyz: FloatArray  # (F, 3) map camera centres
    axes_xyz: FloatArray  # (F, 3) map camera optical axes (world)

    @staticmethod
    def of(the_map: Map) -> MapPoints:
        num_points = len(the_map.points_xyz)
        dim = the_map.features[0].descriptors.shape[1] if the_map.features else 0
        acc = np.zeros((num_points, dim), np.float64)
        frame_points = []
        for feats, index in zip(the_map.features, the_map.point_index, strict=True):
            seen = index >= 0
            desc = feats.descriptors[seen].astype(np.float64)
            desc /= np.maximum(np.linalg.norm(desc, axis=1, keepdims=True), 1e-12)
            np.add.at(acc, index[seen], desc)
            frame_points.append(np.unique(index[seen]))
        acc /= np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-12)
        centres = np.stack([f.world_from_cam.translation for f in the_map.frames]) if the_map.frames else np.zeros((0, 3))
        axes = np.stack([f.world_from_cam.rotation[:, 2] for f in the_map.frames]) if the_map.frames else np.zeros((0, 3))
        return MapPoints(acc.astype(np.float32), frame_points, centres, axes)


def predict(frames: Sequence[QueryFrame], states: Sequence[FrameState], index: int, max_gap: int) -> Pose | None:
    """``cam_from_world`` of frame ``index`` from the localized frames before it, at most
    ``max_gap`` frames back: constant velocity (in time) of the last two, else the last one."""
    before = [
        i for i in range(index - 1, max(-1, index - 1 - max_gap), -1)
        if states[i].localized and states[i].cam_from_world is not None
    ]
    if not before:
        return None
    b = before[0]
    pose_b = states[b].cam_from_world.inverse()  # type: ignore[union-attr]
    if len(before) < 2:
        return pose_b.inverse()
    a = before[1]
    pose_a = states[a].cam_from_world.inverse()  # type: ignore[union-attr]
    dt_ab = frames[b].stamp_ns - frames[a].stamp_ns
    if dt_ab <= 0:
        return pose_b.inverse()
    alpha = (frames[index].stamp_ns - frames[a].stamp_ns) / dt_ab
    return pose_a.interpolate(pose_b, alpha).inverse()


def nearest_map_frames(points: MapPoints, world_from_cam: Pose, count: int, max_view_angle_deg: float = 60.0) -> list[int]:
    """The ``count`` map frames nearest the camera centre whose optical axes are within
    ``max_view_angle_deg`` of its own (they see the ground it sees)."""
    if not len(points.centres_xyz):
        return []
    axis = world_from_cam.rotation[:, 2]
    facing = points.axes_xyz @ axis >= np.cos(np.radians(max_view_angle_deg))
    distance = np.linalg.norm(points.centres_xyz - world_from_cam.translation, axis=1)
    order = [int(j) for j in np.argsort(np.where(facing, distance, np.inf), kind="stable") if facing[j]]
    return order[:count]


def match_projected(
    query: Features,
    camera: Camera,
    cam_from_world: Pose,
    the_map: Map,
    points: MapPoints,
    map_frames: Sequence[int],
    *,
    radius_px: float,
    min_similarity: float,
    ratio: float,
) -> tuple[Correspondences, IntArray]:
    """Keypoints matched to the map points of ``map_frames`` projected near them; the links
    and, per link, a map frame that sees its point."""
    from scipy.spatial import cKDTree

    if not map_frames or not len(query):
        return Correspondences.empty(), np.zeros(0, np.int64)
    candidates = np.unique(np.concatenate([points.frame_points[j] for j in map_frames]))
    owner = np.full(len(the_map.points_xyz), -1, np.int64)
    for j in reversed(map_frames):  # the nearest frame wins
        owner[points.frame_points[j]] = j
    uv, depth = camera.project(cam_from_world, the_map.points_xyz[candidates])
    inside = (
        (depth > 0)
        & (uv[:, 0] > -radius_px) & (uv[:, 0] < camera.width + radius_px)
        & (uv[:, 1] > -radius_px) & (uv[:, 1] < camera.height + radius_px)
    )
    candidates, uv = candidates[inside], uv[inside]
    if len(candidates) < 6:
        return Correspondences.empty(), np.zeros(0, np.int64)
    keypoints = camera.undistort_points(query.keypoints.astype(np.float64))
    neighbours = min(8, len(candidates))
    distance, nearest = cKDTree(uv).query(keypoints, k=neighbours, distance_upper_bound=radius_px)
    distance, nearest = distance.reshape(len(keypoints), -1), nearest.reshape(len(keypoints), -1)
    valid = np.isfinite(distance)
    safe = np.where(valid, nearest, 0)
    desc_q = query.descriptors.astype(np.float32)
    desc_q = desc_q / np.maximum(np.linalg.norm(desc_q, axis=1, keepdims=True), 1e-12)
    sim = np.einsum("nd,nkd->nk", desc_q, points.descriptors[candidates[safe]])
    sim = np.where(valid, sim, -np.inf)
    order = np.argsort(-sim, axis=1)
    best = np.take_along_axis(sim, order[:, :1], axis=1)[:, 0]
    second = np.take_along_axis(sim, order[:, 1:2], axis=1)[:, 0] if neighbours > 1 else np.full(len(best), -np.inf)
    # Lowe's ratio on cosine distances: the best must be clearly nearer than the runner-up
    keep = (best >= min_similarity) & ((1.0 - best) <= ratio * (1.0 - np.maximum(second, -1.0)))
    kp = np.flatnonzero(keep)
    point = candidates[np.take_along_axis(safe, order[:, :1], axis=1)[:, 0][kp]]
    # one keypoint per map point: the most similar
    by_point = np.lexsort((-best[kp], point))
    point_sorted = point[by_point]
    first = np.r_[True, point_sorted[1:] != point_sorted[:-1]] if len(point_sorted) else np.zeros(0, bool)
    kp, point = kp[by_point][first], point_sorted[first]
    corr = Correspondences(
        keypoint_idx=kp.astype(np.int64),
        points_xy=query.keypoints[kp].astype(np.float64),
        points_xyz=the_map.points_xyz[point],
        point_ids=point.astype(np.int64),
    )
    return corr, owner[point]


def track_frame(
    frame: QueryFrame,
    query: Features,
    predicted: Pose,
    the_map: Map,
    points: MapPoints,
    matcher: Matcher,
    config: TrackingConfig,
    global_config: GlobalMatchConfig,
    *,
    support: Mapping[int, int] | None = None,
    seed: int = 0,
) -> FrameState | None:
    """The frame's state tracked from ``predicted`` (``cam_from_world``), or None when no pose
    passes the anchors' guards near the prediction. ``support``: inliers per map frame of the
    frames before (their ``map_support``), which the matcher tries first."""
    if config.method == "projection":
        return _track_by_projection(frame, query, predicted, the_map, points, config, global_config, seed)
    world_from_cam = predicted.inverse()
    nearest = nearest_map_frames(points, world_from_cam, config.map_frames)
    order = list(dict.fromkeys(ranked_map_frames(support or {}) + nearest))[: config.match_frames]
    parts: list[Correspondences] = []
    sources: list[IntArray] = []
    best: FrameState | None = None
    for j in order:
        c, sj = match_map_frames(query, the_map, [j], matcher)
        parts.append(c)
        sources.append(sj)
        corr, src = merged_links(parts, sources)
        if len(corr) < global_config.min_inliers:
            continue
        estimate = estimate_pose(corr, frame.camera, max_error_px=global_config.ransac_max_error_px, seed=seed)
        accepted = _accept(estimate, corr, predicted, config, global_config)
        if accepted is None:
            continue
        best = state_from_estimate(accepted, corr, src, status=LocalizationStatus.ANCHOR, stage="tracking", variant=0, camera=frame.camera)
        # a pose from few inliers gets the next map frame's links too, as global matching's
        # early stop would
        if accepted.num_inliers >= config.confident_inliers:
            break
    return best


def _accept(
    estimate: PoseEstimate | None,
    corr: Correspondences,
    predicted: Pose,
    config: TrackingConfig,
    global_config: GlobalMatchConfig,
) -> PoseEstimate | None:
    """``estimate`` when it passes the anchors' guards and stays near the prediction: a pose
    far from it, relative to how far the camera looks, is a jump (aliasing), not a track."""
    if estimate is None or estimate.num_inliers < max(global_config.min_inliers, config.min_inliers):
        return None
    if not passes_ratio_guard(estimate, global_config):
        return None
    centre = predicted.inverse().translation
    depth = float(np.median(np.linalg.norm(corr.points_xyz - centre, axis=1)))
    moved = float(np.linalg.norm(estimate.world_from_cam.translation - centre))
    turned = rotation_error_deg(estimate.cam_from_world, predicted)
    if turned > config.max_rotation_deg or moved > config.max_translation * depth:
        return None
    return estimate


def _track_by_projection(
    frame: QueryFrame,
    query: Features,
    predicted: Pose,
    the_map: Map,
    points: MapPoints,
    config: TrackingConfig,
    global_config: GlobalMatchConfig,
    seed: int,
) -> FrameState | None:
    world_from_cam = predicted.inverse()
    map_frames = nearest_map_frames(points, world_from_cam, config.map_frames)
    for attempt in range(config.attempts):
        found = _estimate_near(
            frame, query, predicted, the_map, points, map_frames, config.radius_px * (3.0**attempt),
            global_config.ransac_max_error_px, config, seed,
        )
        if found is None or found[0].num_inliers < global_config.min_inliers:
            continue
        # The first matches lean towards the prediction; matching again around each new
        # pose with a tighter radius lets the pose settle where the points are.
        for _ in range(config.refine_rounds):
            again = _estimate_near(
                frame, query, found[0].cam_from_world, the_map, points, map_frames, config.refine_radius_px,
                config.refine_radius_px, config, seed,
            )
            if again is None or again[0].num_inliers < global_config.min_inliers:
                break
            found = again
        estimate, corr, src = found
        if _accept(estimate, corr, predicted, config, global_config) is None:
            continue
        return state_from_estimate(
            estimate, corr, src, status=LocalizationStatus.ANCHOR, stage="tracking", variant=0, camera=frame.camera
        )
    return None


def _estimate_near(
    frame: QueryFrame,
    query: Features,
    cam_from_world: Pose,
    the_map: Map,
    points: MapPoints,
    map_frames: Sequence[int],
    radius_px: float,
    max_error_px: float,
    config: TrackingConfig,
    seed: int,
) -> tuple[PoseEstimate, Correspondences, IntArray] | None:
    """PnP on the keypoints matched to the points projected within ``radius_px`` of them."""
    corr, src = match_projected(
        query, frame.camera, cam_from_world, the_map, points, map_frames,
        radius_px=radius_px, min_similarity=config.min_similarity, ratio=config.ratio,
    )
    estimate = estimate_pose(corr, frame.camera, max_error_px=max_error_px, seed=seed)
    return None if estimate is None else (estimate, corr, src)
