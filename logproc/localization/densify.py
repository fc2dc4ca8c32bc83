"""More links for an anchor: the map points near its pose, matched by projection.

Global matching stops once a pose is confident, with the links of the few map frames matched
so far; they cluster where those frames saw the ground and place the pose loosely. With the
pose known, the points of the map frames nearest it are projected into the frame and matched
by descriptor within a few pixels (no image matcher), and the pose is estimated again on all
links; the anchor keeps the links matching gave.
"""

from __future__ import annotations

import dataclasses

from logproc.frontend.features import Features
from logproc.geometry import translation_error
from logproc.localization.config import GlobalMatchConfig
from logproc.localization.global_match import passes_ratio_guard
from logproc.localization.pose_estimation import (
    Correspondences,
    estimate_pose,
    mahalanobis2,
    pose_covariance,
)
from logproc.localization.state import FrameState, QueryFrame, ranked_map_frames
from logproc.localization.tracking import MapPoints, match_projected, nearest_map_frames
from logproc.mapping.store import Map


def densified(
    frame: QueryFrame, query: Features, state: FrameState, the_map: Map, points: MapPoints,
    config: GlobalMatchConfig, *, seed: int = 0, min_similarity: float = 0.7, ratio: float = 0.9,
) -> FrameState:
    """``state`` (an anchor; ``query`` its variant's features) with its pose estimated again
    on its links and those of the points of the ``config.densify_frames`` map frames nearest
    it projected within ``config.densify_radius_px``; unchanged when that pose explains fewer
    links than the anchor had, fails the aliasing guard, moves more than a tenth of the
    distance to its points, or beyond ``config.densify_max_mahalanobis2`` under the anchor's
    covariance. Its links, inlier count and map support stay those matching gave."""
    if state.cam_from_world is None or config.densify_frames <= 0 or not len(state.link_xyz):
        return state
    world_from_cam = state.cam_from_world.inverse()
    near = nearest_map_frames(points, world_from_cam, config.densify_frames)
    map_frames = list(dict.fromkeys(ranked_map_frames(state.map_support) + near))
    projected, _ = match_projected(
        query, frame.camera, state.cam_from_world, the_map, points, map_frames,
        radius_px=config.densify_radius_px, min_similarity=min_similarity, ratio=ratio,
    )
    if not len(projected):
        return state
    links = Correspondences(state.link_keypoint, state.link_xy, state.link_xyz, state.link_point)
    both = Correspondences.concat([links, projected])
    both = both.select(both.unique_index())
    estimate = estimate_pose(both, frame.camera, max_error_px=config.ransac_max_error_px, seed=seed)
    if estimate is None or estimate.num_inliers < len(links) or not passes_ratio_guard(estimate, config):
        return state
    if translation_error(estimate.world_from_cam, world_from_cam) > 0.1 * state.link_depth:
        return state
    if state.covariance is not None and mahalanobis2(estimate.world_from_cam, world_from_cam, state.covariance) > (
        config.densify_max_mahalanobis2
    ):
        return state  # the projected links pull the pose beyond what the anchor's own allow
    keep = estimate.inlier_links(both)
    # the links stay those matching gave: the whole-mission stages (the plane stage's joint
    # adjustment, refinement's mission points) weigh every link, and projected ones on
    # low-texture ground are noisier
    return dataclasses.replace(
        state,
        cam_from_world=estimate.cam_from_world,
        covariance=pose_covariance(frame.camera, estimate.cam_from_world, both.points_xy[keep], both.points_xyz[keep]),
    )

