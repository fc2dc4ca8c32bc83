"""Densifying an anchor: the map points near its pose, matched by projection, give it a pose
estimated on more links (its own links stay); a pose they would move far, or beyond the anchor's
covariance, is left as it was."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from logproc.geometry import Pose, translation_error
from logproc.recipes import Recipe


def _anchor_from_one_map_frame(simulated: object, simulated_map: object, test_recipe: Recipe) -> tuple:  # type: ignore[type-arg]
    """Mission frame 5 localized on the links of its best retrieved map frame alone."""
    from logproc.frontend.features import make_extractor
    from logproc.frontend.matching import make_matcher
    from logproc.io import open_recording
    from logproc.io.pose_files import read_tum
    from logproc.localization.global_match import match_map_frames, state_from_estimate
    from logproc.localization.pose_estimation import estimate_pose
    from logproc.localization.state import QueryFrame
    from logproc.localization.tracking import MapPoints, nearest_map_frames
    from logproc.mapping.store import open_map
    from logproc.records import LocalizationStatus

    the_map = open_map(simulated_map.map_dir)  # type: ignore[attr-defined]
    points = MapPoints.of(the_map)
    gt = {s.stamp_ns: s.parent_from_child for s in read_tum(simulated.mission_gt_tum)}  # type: ignore[attr-defined]
    with open_recording(simulated.mission_path) as rec:  # type: ignore[attr-defined]
        frame = list(rec.frames())[5]
    assert frame.camera is not None
    q = QueryFrame(5, "f", frame.stamp_ns, frame.log_time_ns, frame.frame_id, frame.camera)
    feats = make_extractor(test_recipe.features).extract(frame.rgb())
    truth = gt[frame.stamp_ns]
    nearest = nearest_map_frames(points, truth, 1)
    corr, src = match_map_frames(feats, the_map, nearest, make_matcher(test_recipe.matching, test_recipe.features.extractor))
    estimate = estimate_pose(corr, q.camera, max_error_px=12.0, seed=0)
    assert estimate is not None
    state = state_from_estimate(estimate, corr, src, status=LocalizationStatus.ANCHOR, stage="global_match", variant=0,
                                camera=q.camera)
    return q, feats, state, the_map, points, truth


def test_densified_anchor_gets_a_new_pose_within_its_covariance_and_keeps_its_links(
    simulated: object, simulated_map: object, test_recipe: Recipe
) -> None:
    from logproc.localization.densify import densified
    from logproc.localization.pose_estimation import mahalanobis2

    q, feats, state, the_map, points, truth = _anchor_from_one_map_frame(simulated, simulated_map, test_recipe)
    config = dataclasses.replace(test_recipe.global_match, densify_frames=6)
    dense = densified(q, feats, state, the_map, points, config)
    assert np.array_equal(dense.link_keypoint, state.link_keypoint)  # the links matching gave
    assert dense.num_inliers == state.num_inliers and dense.map_support == state.map_support
    assert dense.cam_from_world is not None and dense.covariance is not None
    assert state.cam_from_world is not None
    assert not np.allclose(dense.cam_from_world.translation, state.cam_from_world.translation)  # estimated again
    # 2 m altitude: centimetres
    assert translation_error(dense.cam_from_world.inverse(), truth) < 0.05
    off = densified(q, feats, state, the_map, points, dataclasses.replace(config, densify_frames=0))
    assert off is state
    assert state.covariance is not None
    moved = mahalanobis2(dense.cam_from_world.inverse(), state.cam_from_world.inverse(), state.covariance)
    assert 0 < moved < config.densify_max_mahalanobis2 < 1000.0 * moved
    # the same anchor claiming a thousand times less variance: the same move is too far
    sure = dataclasses.replace(state, covariance=state.covariance / 1000.0)
    assert densified(q, feats, sure, the_map, points, config) is sure


def test_a_pose_the_points_would_move_far_is_left_as_it_was(
    simulated: object, simulated_map: object, test_recipe: Recipe
) -> None:
    from logproc.localization.densify import densified

    q, feats, state, the_map, points, truth = _anchor_from_one_map_frame(simulated, simulated_map, test_recipe)
    # the anchor's links are right, its pose half a metre off: the links pull the pose back
    # further than a tenth of the distance to the points, so nothing is changed
    wrong = Pose(truth.rotation, truth.translation + np.array([0.5, 0.0, 0.0]))
    shifted = dataclasses.replace(state, cam_from_world=wrong.inverse())
    config = dataclasses.replace(test_recipe.global_match, densify_frames=6)
    assert densified(q, feats, shifted, the_map, points, config) is shifted


def test_localize_with_densify_times_it_and_stays_accurate(
    simulated: object, simulated_map: object, test_recipe: Recipe, tmp_path: Path
) -> None:
    from logproc.io.pose_files import read_tum
    from logproc.localization.run import localize

    recipe = dataclasses.replace(test_recipe, global_match=dataclasses.replace(test_recipe.global_match, densify_frames=6))
    loc = localize(simulated.mission_path, simulated_map.map_dir, tmp_path / "out.mcap", recipe, quiet=True)  # type: ignore[attr-defined]
    assert loc.timings_s.get("densify", 0) > 0
    gt = {s.stamp_ns: s.parent_from_child for s in read_tum(simulated.mission_gt_tum)}  # type: ignore[attr-defined]
    anchors = [r for r in loc.results if r.status.value == "anchor" and r.world_from_cam is not None]
    assert len(anchors) >= len(loc.results) // 2
    errors = [translation_error(r.world_from_cam, gt[r.stamp_ns]) for r in anchors]  # type: ignore[arg-type]
    assert np.median(errors) < 0.05 and max(errors) < 0.3


def test_mahalanobis2_weighs_position_and_rotation_by_the_covariance() -> None:
    from logproc.geometry import exp_so3
    from logproc.localization.pose_estimation import mahalanobis2

    reference = Pose(np.eye(3), np.zeros(3))
    covariance = np.diag([0.01**2] * 3 + [np.radians(1.0) ** 2] * 3)
    assert abs(mahalanobis2(Pose(np.eye(3), np.array([0.02, 0.0, 0.0])), reference, covariance) - 4.0) < 1e-9
    turned = Pose(exp_so3(np.array([0.0, 0.0, np.radians(3.0)])), np.zeros(3))
    assert abs(mahalanobis2(turned, reference, covariance) - 9.0) < 1e-6
    assert mahalanobis2(turned, reference, np.zeros((6, 6))) == float("inf")
