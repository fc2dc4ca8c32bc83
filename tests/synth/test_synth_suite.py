"""The hard-scene suite: its manifest in the repository, and a tiny render the bench loads."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from logproc.errors import SynthError
from logproc.eval.manifest import load_manifest
from logproc.synth.suite import SEED_SETS, Suite, load_suite, render_suite

SUITE = Path(__file__).resolve().parents[2] / "benchmarks" / "hard_scenes.toml"


@pytest.fixture(scope="module")
def suite() -> Suite:
    return load_suite(SUITE)


def test_the_suite_manifest_loads_and_every_scene_validates(suite: Suite) -> None:
    assert len(suite.scenes) >= 7
    for scene in suite.scenes:
        scene.validate()
        cfg = dataclasses.replace(scene, texture=()).config()
        assert cfg.strength_variation > 0 and cfg.mission_pattern in ("reverse", "cross")
        assert cfg.mission_altitude_m != cfg.map_altitude_m and cfg.mission_tilt_deg != cfg.map_tilt_deg
        assert scene.thresholds == {"tight": (0.03, 5.0), "loose": (0.15, 15.0)}
        assert scene.what
    headings = {round(s.config().mission_heading_deg) % 360 for s in suite.scenes if not s.texture}
    assert 180 in headings and 90 in headings  # reversed and crossing passes
    terrains = {s.config().resolved_terrain for s in suite.scenes if not s.texture}
    assert {"tiles", "hall", "rubble", "plain", "planetary", "underwater"} <= terrains
    assert any(s.texture for s in suite.scenes)  # a real-photo floor
    seen: set[int] = set()
    for name in SEED_SETS:  # each set is new to the ones before it
        assert suite.seeds[name] and not seen & set(suite.seeds[name]), name
        seen |= set(suite.seeds[name])
    names = [c.name for c in suite.cases(["tune", "report"], ["tile_grid"])]
    assert names == ["tile_grid-tune0", "tile_grid-report0", "tile_grid-report1"]


def test_a_photo_scene_needs_the_data_folder(suite: Suite, tmp_path: Path) -> None:
    scene = next(s for s in suite.scenes if s.texture)
    with pytest.raises(SynthError, match="data folder"):
        scene.config()
    cfg = scene.config(data_dir=tmp_path)
    assert cfg.textures == tuple(str(tmp_path / t) for t in scene.texture)


def test_a_tiny_scene_renders_into_a_manifest_the_bench_loads(suite: Suite, tmp_path: Path) -> None:
    cases = suite.cases(["tune"], ["tile_grid"])
    reports = render_suite(suite, tmp_path / "bench", cases, frames=4, size=(96, 72))
    assert [r.case for r in reports] == ["tile_grid-tune0"] and not reports[0].skipped
    manifest = load_manifest(tmp_path / "bench")
    (case,) = manifest.cases
    assert case.name == "tile_grid-tune0" and case.n_query == 4 and not manifest.skipped
    for p in (case.map_recording, case.query_recording, case.query_gt):
        assert p.is_file()
    entry = json.loads((tmp_path / "bench" / "manifest.json").read_text())["cases"]["tile_grid-tune0"]
    d = entry["scene_scale"]["D"]
    # D: the mission flies 1.7 m up, tilted 25 deg: its optical axis meets the floor ~1.9 m away.
    assert d == pytest.approx(1.7 / np.cos(np.radians(25.0)), rel=0.1)
    assert case.thresholds[0].translation_m == pytest.approx(0.03 * d)
    assert case.thresholds[1].translation_m == pytest.approx(0.15 * d)
    assert case.thresholds[0].rotation_deg == 5.0 and case.thresholds[1].rotation_deg == 15.0
    assert entry["split_rule"] == "separate_passes" and entry["n_map"] == 4
    assert len(entry["coverage"]["query_per_frame"]) == 4 and entry["seed_set"] == "tune"
    # Rendering again finds the work done.
    again = render_suite(suite, tmp_path / "bench", cases, frames=4, size=(96, 72))
    assert again[0].skipped and again[0].entry == entry


def test_a_photo_scene_renders_from_a_data_folder(suite: Suite, tmp_path: Path) -> None:
    scene = next(s for s in suite.scenes if s.texture)
    data = tmp_path / "data"
    for k, rel in enumerate(scene.texture):
        (data / rel).parent.mkdir(parents=True, exist_ok=True)
        img = np.full((90, 160, 3), 40 + 20 * k, np.uint8)
        img[::6] = 230
        cv2.imwrite(str(data / rel), img)
    render_suite(suite, tmp_path / "bench", suite.cases(["report"], [scene.name])[:1], frames=3, size=(64, 48), data_dir=data)
    assert [c.name for c in load_manifest(tmp_path / "bench").cases] == [f"{scene.name}-report0"]


def test_a_bad_suite_is_a_synth_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    text = SUITE.read_text().replace('mission_pattern = "reverse"', 'mission_pattern = "spiral"', 1)
    bad.write_text(text)
    with pytest.raises(SynthError, match="spiral"):
        load_suite(bad)
    bad.write_text(SUITE.read_text().replace("report = [1, 2]", "report = [0, 2]"))
    with pytest.raises(SynthError, match="the tune and report seed sets overlap"):
        load_suite(bad)
