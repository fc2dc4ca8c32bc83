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
        assert located >= sum(r.world_from_cam is not None for r in every.results) - 1
