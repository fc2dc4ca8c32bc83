"""Rotated copies of the query: tried for every frame, or only where the upright one fails."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from logproc.recipes import Recipe


def _turned(src: Path, dst: Path) -> Path:
    """The mission with every image turned by 180 degrees (the camera rolled over)."""
    from logproc.io import RecordingWriter, open_recording

    with open_recording(src) as rec, RecordingWriter(dst, "mcap-ros2") as out:
        cam = rec.camera()
        for frame in rec.frames():
            image = np.ascontiguousarray(frame.rgb()[::-1, ::-1])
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


def test_rotations_on_failure_only_cost_where_needed(
    simulated: object, simulated_map: object, test_recipe: Recipe, tmp_path: Path
) -> None:
    from logproc.localization.run import localize

    features = dataclasses.replace(test_recipe.features, query_rotations_deg=(0, 180), rotate_on_failure=True)
    recipe = dataclasses.replace(test_recipe, features=features)
    upright = localize(simulated.mission_path, simulated_map.map_dir, tmp_path / "up.mcap", recipe, quiet=True)  # type: ignore[attr-defined]
    counts = _variants_in_cache(tmp_path / "up.mcap")
    assert counts["rot0"] == len(upright.results)
    assert sum(r.world_from_cam is not None for r in upright.results) >= len(upright.results) * 3 // 4
    # only the frames the upright image did not localize were turned
    assert counts.get("rot180", 0) <= len(upright.results) // 4

    turned = _turned(simulated.mission_path, tmp_path / "turned.mcap")  # type: ignore[attr-defined]
    plain = localize(turned, simulated_map.map_dir, tmp_path / "plain.mcap", test_recipe, quiet=True)  # type: ignore[attr-defined]
    rotated = localize(turned, simulated_map.map_dir, tmp_path / "rot.mcap", recipe, quiet=True)  # type: ignore[attr-defined]
    n_plain = sum(r.world_from_cam is not None for r in plain.results)
    n_rot = sum(r.world_from_cam is not None for r in rotated.results)
    assert n_rot >= len(rotated.results) * 3 // 4 > n_plain
    assert _variants_in_cache(tmp_path / "rot.mcap").get("rot180", 0) >= n_rot // 2
