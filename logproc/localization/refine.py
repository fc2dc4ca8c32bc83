"""Test-time SfM refinement: register the frames still failed after temporal matching.

The reference map and the poses of the frames localized so far (anchors, temporal) stay fixed.
New 3-D points are triangulated from the localized mission frames (their own matches, verified
with their poses), which gives the failed frames more 2D-3D links than the map alone; failed
frames are registered incrementally (nearest to a localized frame first) with a lower inlier
threshold, a pose that jumps away from its neighbours' motion is rejected, and a bundle
adjustment moves only the newly registered poses and the new points.

Mission points get negative ids in the links (``-1 - k`` for point k), map points keep theirs.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from logproc.frontend.matching import Matcher
from logproc.geometry import Pose
from logproc.localization.config import GlobalMatchConfig, RefineConfig, TemporalConfig
from logproc.localization.global_match import state_from_estimate
from logproc.localization.mission_features import as_extracted
from logproc.localization.motion import distance_to_localized, jumps_away
from logproc.localization.state import FeatureSource, FrameState, QueryFrame
from logproc.localization.temporal import localize_from_neighbours, window_anchors
from logproc.mapping.store import Map
from logproc.mapping.triangulation import (
    build_tracks,
    fundamental_from_poses,
    sampson_error_px,
    triangulate_tracks,
)
from logproc.records import LocalizationStatus


@dataclass
class RefineReport:
    registered: int = 0
    mission_points: int = 0
    rejected_jumps: int = 0
    bundle_adjusted: bool = False


def _pose_pairs(states: Sequence[FrameState], gap: int, touching: Collection[int] | None = None) -> list[tuple[int, int]]:
    """Localized pairs up to ``gap`` apart (same variant), only those with a frame in
    ``touching`` when given."""
    loc = [i for i, s in enumerate(states) if s.localized]
    pairs = []
    for k, i in enumerate(loc):
        for j in loc[k + 1 :]:
            if j - i > gap:
                break
            if states[i].variant != states[j].variant:
                continue
            if touching is None or i in touching or j in touching:
                pairs.append((i, j))
    return pairs


#: raw matches of a mission pair (i, j, variant): (M, 2) keypoint indices
PairMatchCache = dict[tuple[int, int, int], NDArray[np.int64]]


def triangulate_mission_points(
    frames: Sequence[QueryFrame],
    states: list[FrameState],
    source: FeatureSource,
    matcher: Matcher,
    *,
    gap: int = 3,
    max_epipolar_error_px: float = 3.0,
    max_reprojection_error_px: float = 3.0,
    min_triangulation_angle_deg: float = 1.0,
    first_id: int = 0,
    touching: Collection[int] | None = None,
    cache: PairMatchCache | None = None,
) -> int:
    """Triangulate points seen by localized mission frames up to ``gap`` apart and add them to
    those frames' links (keypoints already linked keep their link). Returns the point count.

    ``touching``: only points seen by one of these frames (the ones failed frames borrow
    links from); ``cache`` keeps the pairs' matches between calls (a frame's features and
    the poses of frames already localized do not change between refinement rounds)."""
    pairs = _pose_pairs(states, gap, touching)
    if not pairs:
        return 0
    involved = sorted({i for p in pairs for i in p})
    local = {i: k for k, i in enumerate(involved)}
    feats = {i: source.features(i, states[i].variant) for i in involved}
    matchable = {i: as_extracted(f, states[i].variant) for i, f in feats.items()}  # what the matcher sees
    poses = [states[i].cam_from_world.inverse() for i in involved]  # type: ignore[union-attr]
    cams = [frames[i].camera for i in involved]
    matches = []
    by_first: dict[int, list[int]] = {}
    for i, j in pairs:
        by_first.setdefault(i, []).append(j)
    pair_list: list[tuple[int, int]] = []
    known: PairMatchCache = {} if cache is None else cache
    for i, partners in by_first.items():
        todo = [j for j in partners if (i, j, states[i].variant) not in known]
        found = matcher.match_many(matchable[i], [matchable[j] for j in todo]) if todo else []
        for j, m in zip(todo, found, strict=True):
            known[i, j, states[i].variant] = m.indices.astype(np.int64)
        for j in partners:
            idx = known[i, j, states[i].variant]
            if len(idx):
                F = fundamental_from_poses(cams[local[i]], poses[local[i]], cams[local[j]], poses[local[j]])
                xy_i = frames[i].camera.undistort_points(feats[i].keypoints[idx[:, 0]].astype(np.float64))
                xy_j = frames[j].camera.undistort_points(feats[j].keypoints[idx[:, 1]].astype(np.float64))
                idx = idx[sampson_error_px(F, xy_i, xy_j) <= max_epipolar_error_px]
            pair_list.append((local[i], local[j]))
            matches.append(idx.astype(np.int64))
    tracks = build_tracks([len(feats[i]) for i in involved], pair_list, matches)
    tri = triangulate_tracks(
        tracks,
        [feats[i].keypoints.astype(np.float64) for i in involved],
        cams,
        poses,
        max_reprojection_error_px=max_reprojection_error_px,
        min_triangulation_angle_deg=min_triangulation_angle_deg,
    )
    for k, i in enumerate(involved):
        sel = tri.tracks.image == k
        kp = tri.tracks.keypoint[sel]
        track = tri.tracks.track[sel]
        state = states[i]
        fresh = ~np.isin(kp, state.link_keypoint)
        state.link_keypoint = np.concatenate([state.link_keypoint, kp[fresh]])
        state.link_point = np.concatenate([state.link_point, -1 - (first_id + track[fresh])])
        state.link_xyz = np.concatenate([state.link_xyz, tri.points_xyz[track[fresh]]])
        state.link_xy = np.concatenate([state.link_xy, feats[i].keypoints[kp[fresh]].astype(np.float64)])
    return len(tri.points_xyz)


def refine(
    frames: Sequence[QueryFrame],
    states: list[FrameState],
    source: FeatureSource,
    the_map: Map,
    matcher: Matcher,
    config: RefineConfig,
    temporal: TemporalConfig,
    global_config: GlobalMatchConfig,
    *,
    rounds: int = 3,
    max_jump_steps: float = 4.0,
    seed: int = 0,
) -> RefineReport:
    """Register failed frames in place on ``states``; returns what was done."""
    from logproc.localization.pose_estimation import estimate_pose

    report = RefineReport()
    refined: list[int] = []
    pair_matches: PairMatchCache = {}
    for _ in range(rounds):
        failed = [f.index for f in frames if not states[f.index].localized]
        if not failed:
            break  # mission points only serve registration: none to register, none needed
        # Failed frames borrow links only from their window's anchors: points elsewhere
        # would cost matching and serve nothing.
        lenders = {a for i in failed for a in window_anchors(i, states, temporal.window, temporal.max_anchors)}
        report.mission_points += triangulate_mission_points(
            frames, states, source, matcher, first_id=report.mission_points, touching=lenders, cache=pair_matches
        )
        failed.sort(key=lambda i: distance_to_localized(i, states))
        new = 0
        for i in failed:
            anchors = window_anchors(i, states, temporal.window, temporal.max_anchors)
            if not anchors:
                continue
            corr, src, variant, _ = localize_from_neighbours(
                frames[i], anchors, states, source, the_map, matcher, map_frames=temporal.map_frames
            )
            estimate = estimate_pose(corr, frames[i].camera, max_error_px=global_config.ransac_max_error_px, seed=seed)
            if estimate is None or estimate.num_inliers < config.min_inliers:
                if estimate is not None:
                    states[i].best_failed_inliers = max(states[i].best_failed_inliers, estimate.num_inliers)
                states[i].stage = "refine"
                continue
            if jumps_away(i, states, estimate.world_from_cam.translation, max_jump_steps, temporal.window):
                report.rejected_jumps += 1
                states[i].stage = "refine"
                continue
            states[i] = state_from_estimate(
                estimate, corr, src, status=LocalizationStatus.REFINED, stage="refine", variant=variant, camera=frames[i].camera
            )
            refined.append(i)
            new += 1
        report.registered += new
        if new == 0:
            break
    if config.bundle_adjust and refined:
        report.bundle_adjusted = bundle_adjust_refined(frames, states, refined)
    return report


def bundle_adjust_refined(
    frames: Sequence[QueryFrame], states: list[FrameState], refined: Sequence[int]
) -> bool:
    """Bundle-adjust the refined poses and the mission points; map points and the poses of
    anchors and temporal frames are constant. Uses the frames' link observations."""
    import pycolmap

    from logproc.geometry import colmap_from_opencv_pixels
    from logproc.mapping.bundle import solve_bundle

    localized = [i for i, s in enumerate(states) if s.localized]
    rec = pycolmap.Reconstruction()
    camera_ids: dict[object, int] = {}
    point_ids: dict[int, int] = {}
    observations: dict[int, list[tuple[int, int]]] = {}
    xyz: dict[int, NDArray[np.float64]] = {}
    refined_set = set(refined)
    for i in localized:
        cam = frames[i].camera
        if cam not in camera_ids:
            camera_ids[cam] = len(camera_ids) + 1
            rec.add_camera_with_trivial_rig(cam.to_pycolmap(camera_ids[cam]))
        st = states[i]
        # keypoints of this frame that are linked, as the image's 2-D points
        image = pycolmap.Image(
            name=frames[i].name,
            keypoints=colmap_from_opencv_pixels(st.link_xy),
            camera_id=camera_ids[cam],
            image_id=i + 1,
        )
        rec.add_image_with_trivial_frame(image, st.cam_from_world.to_pycolmap())  # type: ignore[union-attr]
        for k, (pid, p) in enumerate(zip(st.link_point, st.link_xyz, strict=True)):
            observations.setdefault(int(pid), []).append((i + 1, k))
            xyz[int(pid)] = p
    # Points seen by a refined frame; Ceres needs every point in two images at least.
    useful = {
        pid: obs
        for pid, obs in observations.items()
        if len({o[0] for o in obs}) >= 2 and any(o[0] - 1 in refined_set for o in obs)
    }
    if not useful:
        return False
    config = pycolmap.BundleAdjustmentConfig()
    for pid, obs in useful.items():
        track = pycolmap.Track()
        for image_id, k in obs:
            track.add_element(image_id, k)
        new_id = rec.add_point3D(xyz[pid], track, np.zeros(3, np.uint8))
        point_ids[pid] = new_id
        if pid >= 0:
            config.add_constant_point(new_id)
    for i in localized:
        config.add_image(i + 1)
        if i not in refined_set:
            config.set_constant_rig_from_world_pose(rec.image(i + 1).frame_id)
    solve_bundle(rec, config, refine_poses=True)
    for i in refined:
        states[i].cam_from_world = Pose.from_pycolmap(rec.image(i + 1).cam_from_world())
    return True
