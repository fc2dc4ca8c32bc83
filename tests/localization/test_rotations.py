"""Rotated copies of the query: tried for every frame, or only where the upright one fails."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from logproc.recipes import Recipe


def _turned(src: Path, dst: Path) -> Path:
    """The mission with every image turned by 90 degrees clockwise (the camera mounted
    sideways), with its intrinsics turned alike: the survey never looked that way."""
    from logproc.geometry import Camera
    from logproc.io import RecordingWriter, open_recording

    with open_recording(src) as rec, RecordingWriter(dst, "mcap-ros2") as out:
        c = rec.camera()
        # clockwise: pixel (x, y) -> (H - 1 - y, x)
        cam = Camera(c.height, c.width, c.fy, c.fx, c.height - 1 - c.cy, c.cx)
        for frame in rec.frames():
            image = np.ascontiguousarray(np.rot90(frame.rgb(), k=-1))
            out.write_camera_info("/camera/camera_info", frame.stamp_ns, frame.log_time_ns, cam, frame.frame_id)
            out.write_image("/camera/image/compressed", frame.stamp_ns, frame.log_time_ns, image, frame.frame_id)
    return dst


def _variants_in_cache(out: Path) -> dict[str, int]:
    """How many frames have features of each rotation variant in the mission cache."""
    from collections import Counter

    from logproc.frontend.feature_cache import FeatureCache

    cache_file = next((out.parent / (out.name + ".cache")).glob("features-*.h5"))
    with FeatureCache(cache_file, None, mode="r") as cache:
        return dict(Counter(n.split("@")[1] if "@" in n else "rot0" for n in cache.names()))


def _turned_count(out: Path) -> int:
    import json

    from logproc.io import open_recording

    with open_recording(out) as rec:
        return int(json.loads(rec.metadata()["logproc.stages"]["per_frame"])["turned"])


def test_rotations_on_failure_only_cost_where_needed(
    simulated: object, simulated_map: object, test_recipe: Recipe, tmp_path: Path
) -> None:
    from logproc.localization.run import localize

    always = dataclasses.replace(test_recipe, features=dataclasses.replace(test_recipe.features, query_rotations_deg=(0, 90)))
    later = dataclasses.replace(always, features=dataclasses.replace(always.features, rotate_on_failure=True))
    turned = _turned(simulated.mission_path, tmp_path / "turned.mcap")  # type: ignore[attr-defined]
    for mission, name in ((simulated.mission_path, "up"), (turned, "turned")):  # type: ignore[attr-defined]
        every = localize(mission, simulated_map.map_dir, tmp_path / f"{name}-always.mcap", always, quiet=True)  # type: ignore[attr-defined]
        lazy = localize(mission, simulated_map.map_dir, tmp_path / f"{name}-later.mcap", later, quiet=True)  # type: ignore[attr-defined]
        n = len(lazy.results)
        assert _variants_in_cache(tmp_path / f"{name}-always.mcap") == {"rot0": n, "rot90": n}
        counts = _variants_in_cache(tmp_path / f"{name}-later.mcap")
        # the rotated copy exists exactly for the frames the upright one did not localize
        assert counts["rot0"] == n and counts.get("rot90", 0) == _turned_count(tmp_path / f"{name}-later.mcap")
        assert counts.get("rot90", 0) < n
        located = sum(r.world_from_cam is not None for r in lazy.results)
        if name == "up":  # where the upright copy localizes, trying the turned one later loses nothing
            assert located >= sum(r.world_from_cam is not None for r in every.results) - 1
        else:  # sideways, the upright copy fails and the turned one is tried for those frames
            assert located > 0 and _turned_count(tmp_path / f"{name}-later.mcap") > 0



def test_a_turned_copy_matches_the_map_like_the_upright_image(
    simulated: object, simulated_map: object, test_recipe: Recipe
) -> None:
    """A map frame's image turned by 90 or 180 degrees: its copy turned back matches the map
    frame as the upright image does (the matcher sees the copy's keypoints where they were
    extracted), and its links land on the same map points, at the turned image's pixels."""
    from logproc.frontend.features import make_extractor
    from logproc.frontend.matching import make_matcher
    from logproc.io import open_recording
    from logproc.localization.global_match import match_map_frames
    from logproc.localization.mission_features import (
        extract_variants,
        rotate_image,
        unrotate_keypoints,
    )
    from logproc.mapping.store import open_map

    the_map = open_map(simulated_map.map_dir)  # type: ignore[attr-defined]
    extractor = make_extractor(test_recipe.features)
    matcher = make_matcher(test_recipe.matching, test_recipe.features.extractor)
    with open_recording(simulated.map_path) as rec:  # type: ignore[attr-defined]
        image = next(iter(rec.frames())).rgb()
    upright, _ = match_map_frames(extract_variants(extractor, image, [0])[0], the_map, [0], matcher)
    assert len(upright) > 30
    for turn in (90, 180):
        copy = extract_variants(extractor, np.ascontiguousarray(rotate_image(image, -turn)), [turn])[turn]
        links, _ = match_map_frames(copy, the_map, [0], matcher, variant=turn)
        assert len(links) > 0.8 * len(upright)
        shared = np.intersect1d(links.point_ids, upright.point_ids)
        assert len(shared) > 0.8 * len(upright)
        # a point's pixel in the turned image, mapped upright, is its pixel in the upright one
        h, w = image.shape[:2]
        up_xy = dict(zip(upright.point_ids.tolist(), upright.points_xy.tolist(), strict=True))
        mapped = unrotate_keypoints(links.points_xy.astype(np.float32), 360 - turn, w, h)
        near = [np.hypot(*(xy - up_xy[p])) < 3 for p, xy in zip(links.point_ids.tolist(), mapped, strict=True) if p in up_xy]
        assert np.mean(near) > 0.9


def test_a_mission_turned_sideways_localizes_through_its_turned_copy(
    simulated: object, simulated_map: object, test_recipe: Recipe, tmp_path: Path
) -> None:
    """The copy turned back upright matches the survey: the matcher sees its keypoints where
    they were extracted, and the poses come out in the turned camera (same camera centres)."""
    from logproc.localization.run import localize

    recipe = dataclasses.replace(test_recipe, features=dataclasses.replace(test_recipe.features, query_rotations_deg=(0, 90)))
    turned = _turned(simulated.mission_path, tmp_path / "turned.mcap")  # type: ignore[attr-defined]
    up = localize(simulated.mission_path, simulated_map.map_dir, tmp_path / "up.mcap", recipe, quiet=True)  # type: ignore[attr-defined]
    side = localize(turned, simulated_map.map_dir, tmp_path / "side.mcap", recipe, quiet=True)  # type: ignore[attr-defined]
    both = [(a, b) for a, b in zip(up.results, side.results, strict=True) if a.world_from_cam and b.world_from_cam]
    assert len(both) >= 0.8 * sum(r.world_from_cam is not None for r in up.results) > 0
    gaps = [float(np.linalg.norm(a.world_from_cam.translation - b.world_from_cam.translation)) for a, b in both]  # type: ignore[union-attr]
    assert float(np.median(gaps)) < 0.05
