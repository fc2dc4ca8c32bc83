"""Tracking: frames after a localized one are matched against the map frames near their
predicted pose instead of the retrieved ones, under the anchors' guards."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from logproc.geometry import Pose, rotation_error_deg, translation_error
from logproc.recipes import Recipe


def _gt(simulated: object) -> dict[int, Pose]:
    from logproc.io.pose_files import read_tum

    return {s.stamp_ns: s.parent_from_child for s in read_tum(simulated.mission_gt_tum)}  # type: ignore[attr-defined]


@pytest.mark.parametrize("method", ["matcher", "projection"])
def test_tracked_frames_are_as_good_as_anchors(
    simulated: object, simulated_map: object, test_recipe: Recipe, tmp_path: Path, method: str
) -> None:
    from logproc.localization.run import localize

    recipe = dataclasses.replace(
        test_recipe, tracking=dataclasses.replace(test_recipe.tracking, enabled=True, method=method)  # type: ignore[arg-type]
    )
    loc = localize(simulated.mission_path, simulated_map.map_dir, tmp_path / "out.mcap", recipe, quiet=True)  # type: ignore[attr-defined]
    gt = _gt(simulated)
    tracked = [r for r in loc.results if r.stage == "tracking"]
    assert len(tracked) >= len(loc.results) // 2  # tracking takes over after the first frames
    assert loc.timings_s.get("tracking", 0) > 0
    errors = [translation_error(r.world_from_cam, gt[r.stamp_ns]) for r in tracked if r.world_from_cam is not None]
    angles = [rotation_error_deg(r.world_from_cam, gt[r.stamp_ns]) for r in tracked if r.world_from_cam is not None]
    # 2 m altitude: a few centimetres and about a degree, as global matching gives
    assert np.median(errors) < 0.05 and np.median(angles) < 1.5
    assert max(errors) < 0.3


def test_prediction_is_constant_velocity_in_time() -> None:
    from logproc.geometry import Camera
    from logproc.localization.state import FrameState, QueryFrame
    from logproc.localization.tracking import predict
    from logproc.records import LocalizationStatus

    cam = Camera(64, 48, 50.0, 50.0, 31.5, 23.5)
    frames = [QueryFrame(i, str(i), 1_000_000_000 * t, 0, "c", cam) for i, t in enumerate((0, 1, 3))]

    def at(x: float) -> FrameState:
        world_from_cam = Pose(np.eye(3), np.array([x, 0.0, 0.0]))
        return FrameState(status=LocalizationStatus.ANCHOR, cam_from_world=world_from_cam.inverse())

    states = [at(0.0), at(1.0)]
    predicted = predict(frames, [*states, FrameState()], 2, max_gap=3)
    assert predicted is not None
    np.testing.assert_allclose(predicted.inverse().translation, [3.0, 0.0, 0.0], atol=1e-9)
    assert predict(frames, [FrameState(), FrameState(), FrameState()], 2, max_gap=3) is None
    only_one = predict(frames, [FrameState(), at(1.0), FrameState()], 2, max_gap=3)
    assert only_one is not None and np.allclose(only_one.inverse().translation, [1.0, 0.0, 0.0])


def test_a_pose_far_from_the_prediction_is_refused(simulated: object, simulated_map: object, test_recipe: Recipe) -> None:
    """A prediction a metre off (2 m altitude) gives matches and even a pose, but not a track."""
    from logproc.frontend.features import make_extractor
    from logproc.frontend.matching import make_matcher
    from logproc.io import open_recording
    from logproc.localization.state import QueryFrame
    from logproc.localization.tracking import MapPoints, track_frame
    from logproc.mapping.store import open_map

    the_map = open_map(simulated_map.map_dir)  # type: ignore[attr-defined]
    points = MapPoints.of(the_map)
    gt = _gt(simulated)
    extractor = make_extractor(test_recipe.features)
    matcher = make_matcher(test_recipe.matching, test_recipe.features.extractor)
    config = dataclasses.replace(test_recipe.tracking, enabled=True, match_frames=1)
    with open_recording(simulated.mission_path) as rec:  # type: ignore[attr-defined]
        frame = list(rec.frames())[5]
    assert frame.camera is not None
    q = QueryFrame(0, "f", frame.stamp_ns, frame.log_time_ns, frame.frame_id, frame.camera)
    feats = extractor.extract(frame.rgb())
    truth = gt[frame.stamp_ns]
    good = track_frame(q, feats, truth.inverse(), the_map, points, matcher, config, test_recipe.global_match)
    assert good is not None and good.stage == "tracking"
    off = Pose(truth.rotation, truth.translation + np.array([1.0, 0.0, 0.0]))
    # the same map frames are tried (support from the good pose), so matching succeeds; the
    # pose then lies a metre from the prediction and is not taken
    assert track_frame(
        q, feats, off.inverse(), the_map, points, matcher, config, test_recipe.global_match,
        support=good.map_support,
    ) is None
