"""The localize and map drivers keep nothing stale and say what looks wrong: caches keyed by
image content, degenerate maps refused, mismatched cameras warned about, ranges checked."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from logproc.errors import MapError, RecipeError
from logproc.geometry import Camera, Pose
from logproc.recipes import Recipe, load_recipe


def _rewrite(src: Path, dst: Path, *, image: object = None, camera: Camera | None = None, poses: bool = False) -> Path:
    """A copy of recording ``src`` with the same stamps: images through ``image(frame)``,
    intrinsics replaced by ``camera``, and (``poses``) every map pose the first one."""
    from logproc.io import RecordingWriter, open_recording

    with open_recording(src) as rec, RecordingWriter(dst, "mcap-ros2") as out:
        cam = camera or rec.camera()
        first = None
        if poses:
            for sample in rec.poses():
                first = first or sample.parent_from_child
                out.write_pose("/gt/camera_pose", dataclasses.replace(sample, parent_from_child=first))
        for frame in rec.frames():
            pixels = frame.rgb() if image is None else image(frame)  # type: ignore[operator]
            out.write_camera_info("/camera/camera_info", frame.stamp_ns, frame.log_time_ns, cam, frame.frame_id)
            out.write_image("/camera/image/compressed", frame.stamp_ns, frame.log_time_ns, pixels, frame.frame_id)
    return dst


def test_another_mission_with_the_same_stamps_gets_fresh_features(
    simulated: object, simulated_map: object, test_recipe: Recipe, tmp_path: Path
) -> None:
    from logproc.frontend.feature_cache import FeatureCache
    from logproc.localization.run import localize

    out = tmp_path / "out.mcap"
    first = localize(simulated.mission_path, simulated_map.map_dir, out, test_recipe, quiet=True)  # type: ignore[attr-defined]
    flipped = _rewrite(simulated.mission_path, tmp_path / "flipped.mcap", image=lambda f: np.ascontiguousarray(f.rgb()[::-1, ::-1]))  # type: ignore[attr-defined]
    second = localize(flipped, simulated_map.map_dir, out, test_recipe, quiet=True, overwrite=False)  # type: ignore[attr-defined]
    cache_file = next((tmp_path / "out.mcap.cache").glob("features-*.h5"))
    with FeatureCache(cache_file, None, mode="r") as cache:
        name = cache.names()[0]
        kept = cache.get(name).keypoints
    # the cache now holds the flipped frames' features, not the first mission's
    from logproc.frontend.features import make_extractor
    from logproc.io import open_recording

    with open_recording(flipped) as rec:
        image = next(iter(rec.frames())).rgb()
    fresh = make_extractor(test_recipe.features).extract(image).keypoints
    np.testing.assert_allclose(kept, fresh, atol=1e-3)
    poses_a = [r.world_from_cam for r in first.results]
    poses_b = [r.world_from_cam for r in second.results]
    assert any((a is None) != (b is None) or (a is not None and b is not None and not np.allclose(a.translation, b.translation))
               for a, b in zip(poses_a, poses_b, strict=True))


def test_a_map_whose_poses_do_not_move_is_refused(simulated: object, test_recipe: Recipe, tmp_path: Path) -> None:
    from logproc.mapping.build import build_map

    still = _rewrite(simulated.map_path, tmp_path / "still.mcap", poses=True)  # type: ignore[attr-defined]
    with pytest.raises(MapError) as info:
        build_map(still, tmp_path / "map", test_recipe, quiet=True)
    assert "do not move" in info.value.one_line() and str(still) in info.value.one_line()


def test_a_rebuild_from_another_recording_reextracts(simulated: object, test_recipe: Recipe, tmp_path: Path) -> None:
    from logproc.frontend.feature_cache import FeatureCache
    from logproc.mapping.build import build_map
    map_dir = tmp_path / "map"
    build_map(simulated.map_path, map_dir, test_recipe, quiet=True)  # type: ignore[attr-defined]
    with FeatureCache(map_dir / "features.h5", None, mode="r") as cache:
        before = {n: cache.get(n).keypoints.copy() for n in cache.names()}
    darker = _rewrite(simulated.map_path, tmp_path / "darker.mcap", image=lambda f: (f.rgb() // 2).astype(np.uint8), poses=False)  # type: ignore[attr-defined]
    # the same stamps, other images (poses from the original's TUM)
    from logproc.io.recording import ReadOptions

    build_map(darker, map_dir, test_recipe, ReadOptions(pose_file=simulated.map_gt_tum), quiet=True)  # type: ignore[attr-defined]
    with FeatureCache(map_dir / "features.h5", None, mode="r") as cache:
        changed = sum(not np.array_equal(before[n], cache.get(n).keypoints) for n in before if n in cache)
    assert changed > len(before) // 2


def test_mission_intrinsics_unlike_the_map_are_warned_about(
    simulated: object, simulated_map: object, test_recipe: Recipe, tmp_path: Path
) -> None:
    from logproc.io import open_recording
    from logproc.localization.run import localize

    with open_recording(simulated.mission_path) as rec:  # type: ignore[attr-defined]
        cam = rec.camera()
    doubled = dataclasses.replace(cam, fx=cam.fx * 2, fy=cam.fy * 2)
    mission = _rewrite(simulated.mission_path, tmp_path / "f2.mcap", camera=doubled)  # type: ignore[attr-defined]
    loc = localize(mission, simulated_map.map_dir, tmp_path / "out.mcap", test_recipe, quiet=True)  # type: ignore[attr-defined]
    assert any("differs from the map's" in w for w in loc.warnings)
    with open_recording(tmp_path / "out.mcap") as rec:
        said = json.loads(rec.metadata()["logproc.warnings"]["warnings"])
    assert any("one calibration is wrong" in w for w in said)
    same = localize(simulated.mission_path, simulated_map.map_dir, tmp_path / "same.mcap", test_recipe, quiet=True)  # type: ignore[attr-defined]
    assert not any("differs from the map's" in w for w in same.warnings)


@pytest.mark.parametrize(
    ("table", "line", "message"),
    [
        ("retrieval", "top_k = -3", "top_k must be > 0"),
        ("global_match", "min_inliers = -5", "min_inliers must be > 0"),
        ("global_match", "min_inlier_ratio = nan", "min_inlier_ratio must be a finite number"),
        ("tracking", "radius_px = 0.0", "radius_px must be > 0"),
        ("features", 'extractor = "superpoint"', "must be one of"),
    ],
)
def test_recipe_ranges_are_checked(tmp_path: Path, table: str, line: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(f'extends = "default"\n[{table}]\n{line}\n')
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    text = info.value.one_line()
    assert message in text and str(path) in text and table in text


def test_lost_mode_spaces_global_matching_out() -> None:
    from logproc.localization.run import _Lost
    from logproc.localization.state import FrameState
    from logproc.records import LocalizationStatus

    lost = _Lost(after=3, stride=4)
    tried = []
    for _ in range(15):
        skip = lost.skip()
        tried.append(not skip)
        lost.update(FrameState())  # failed
    assert tried == [True] * 3 + [False, False, False, True] * 3
    lost.update(FrameState(status=LocalizationStatus.ANCHOR, cam_from_world=Pose.identity()))
    assert not lost.skip()
    assert not _Lost(after=0, stride=4).skip()
    waiting = _Lost(after=3, stride=4)
    waiting.update(FrameState())  # one failure so far
    assert not waiting.undecided(1)  # even if the frame out fails: 2 < 3
    assert waiting.undecided(2)  # two more failures would reach lost mode
    assert not _Lost(after=0, stride=4).undecided(10)


def test_frames_matched_side_by_side_give_the_sequential_run_bit_for_bit(
    simulated: object, simulated_map: object, test_recipe: Recipe, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Global matching in a thread pool (two threads) against one frame after the other: the
    same frames matched, skipped by lost mode and localized, with the same poses."""
    import torch

    from logproc.localization import run

    parallel_runs = []
    real = run._parallel_global_phase
    monkeypatch.setattr(run, "_parallel_global_phase", lambda *a, **k: parallel_runs.append(a[3]) or real(*a, **k))

    blank = np.zeros((240, 320, 3), np.uint8)
    mission = _rewrite(
        simulated.mission_path, tmp_path / "gap.mcap",  # type: ignore[attr-defined]
        image=lambda f: blank if 4 <= f.index < 13 else f.rgb(),
    )
    recipe = dataclasses.replace(
        test_recipe,
        plane=dataclasses.replace(test_recipe.plane, mode="off"),
        global_match=dataclasses.replace(test_recipe.global_match, lost_after=2, lost_stride=3),
    )
    threads = torch.get_num_threads()
    runs = []
    try:
        for n in (1, 2):
            torch.set_num_threads(n)
            out = tmp_path / f"out{n}.mcap"
            result = run.localize(mission, simulated_map.map_dir, out, recipe, quiet=True)  # type: ignore[attr-defined]
            runs.append((result, json.loads(_metadata(out)["logproc.stages"]["per_frame"])))
    finally:
        torch.set_num_threads(threads)
    (one, one_counts), (two, two_counts) = runs
    assert parallel_runs == [2]  # the second run matched two frames at a time
    assert one_counts == two_counts and one_counts.get("lost", 0) >= 3  # lost mode acted
    assert [r.status for r in one.results] == [r.status for r in two.results]
    assert sum(r.world_from_cam is not None for r in one.results) >= 8
    for a, b in zip(one.results, two.results, strict=True):
        if a.world_from_cam is not None:
            assert b.world_from_cam is not None
            assert np.array_equal(a.world_from_cam.matrix, b.world_from_cam.matrix)


def _metadata(path: Path) -> dict[str, dict[str, str]]:
    from logproc.io.mcap_source import McapSource

    source = McapSource(path)
    try:
        return source.metadata()
    finally:
        source.close()
