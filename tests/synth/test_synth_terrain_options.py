"""The simulator's ground options: relief, boulders, the extra terrains, photo mosaics and
their rectification, mission patterns, the clearance check, the coverage check."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from logproc.cli import main
from logproc.cli.synth import _PATTERNS, _TERRAINS
from logproc.errors import SynthError
from logproc.synth import SynthConfig, build_site, plan_simulation, simulate
from logproc.synth.config import MISSION_PATTERNS
from logproc.synth.coverage import mission_coverage
from logproc.synth.terrain import TERRAINS, build_scene, rectify_oblique

BOUNDS = (-2.0, -1.5, 2.0, 1.5)
SURVEY = (-1.0, -0.8, 1.0, 0.8)


def _heights(env: str, **kw: float) -> np.ndarray:
    return build_scene(env, BOUNDS, SURVEY, texel_m=0.02, seed=4, **kw).height.heights  # type: ignore[arg-type]


@pytest.mark.parametrize("env", ["underwater", "planetary", "rubble", "plain"])
def test_relief_scales_the_large_scale_relief(env: str) -> None:
    flat, base, high = (_heights(env, relief=r) for r in (0.0, 1.0, 3.0))
    # The same seed: what relief scales is the smooth swell; removing it leaves the small stuff.
    swell_1 = base - flat
    swell_3 = high - flat
    assert swell_1.std() > 0.005
    assert swell_3.std() == pytest.approx(3.0 * swell_1.std(), rel=0.15)


@pytest.mark.parametrize("env", ["underwater", "planetary", "plain"])
def test_boulders_add_big_rocks(env: str) -> None:
    none = _heights(env)
    some = _heights(env, boulders=0.5)
    np.testing.assert_array_equal(none, _heights(env, boulders=0.0))  # default: unchanged
    # Over 12 m^2 at 0.5 per m^2: several big rocks, each ~0.1-0.45 m high.
    tall = (some - none) > 0.08
    assert tall.mean() > 0.01
    assert (some - none).max() > 0.15


def test_extra_terrains_have_their_shapes() -> None:
    tiles = build_scene("tiles", BOUNDS, SURVEY, texel_m=0.004, seed=2)
    assert np.ptp(tiles.height.heights) < 0.01  # a flat floor
    tile_m = tiles.info["tile_m"]
    # Repetitive: the albedo along x correlates with itself shifted by one tile.
    row = tiles.texture.levels[0][tiles.texture.grid.shape[0] // 2, :, 2]
    k = round(tile_m / tiles.texture.grid.cell)
    a, b = row[:-k] - row.mean(), row[k:] - row.mean()
    assert float((a * b).mean() / (a.std() * b.std())) > 0.5
    rubble = build_scene("rubble", BOUNDS, SURVEY, texel_m=0.02, seed=2)
    assert rubble.info["blocks"] > 20 and np.ptp(rubble.height.heights) > 0.2
    hall = build_scene("hall", BOUNDS, SURVEY, texel_m=0.01, seed=2)
    assert np.percentile(hall.height.heights, 50) == pytest.approx(0.0, abs=0.005)  # mostly floor
    plain = build_scene("plain", BOUNDS, SURVEY, texel_m=0.01, seed=2)
    seafloor = build_scene("underwater", BOUNDS, SURVEY, texel_m=0.01, seed=2)
    # Low texture: less albedo contrast than the seafloor.
    assert plain.texture.levels[0][..., 1].std() < 0.5 * seafloor.texture.levels[0][..., 1].std()


def test_cli_lists_match_the_simulator() -> None:
    assert set(_TERRAINS) == set(TERRAINS)
    assert set(_PATTERNS) == set(MISSION_PATTERNS)


def test_rectified_oblique_photo_is_a_top_view() -> None:
    # A photo of ground stripes x = const (4 cm period), taken from height 1, 30 deg below the horizon.
    w, h, hfov, pitch = 320, 240, 60.0, 30.0
    f = (w / 2) / np.tan(np.radians(hfov) / 2)
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    x, y = (uu - (w - 1) / 2) / f, (vv - (h - 1) / 2) / f
    th = np.radians(pitch)
    t = 1.0 / (np.sin(th) + y * np.cos(th))
    ground_x = np.where(t > 0, x * t, 0.0)
    photo = np.repeat((127 + 120 * np.sin(2 * np.pi * ground_x / 0.04))[:, :, None], 3, axis=2).astype(np.uint8)
    top = rectify_oblique(photo, hfov, pitch)[:, :, 0].astype(float)
    # In the top view the stripes are vertical: each column is nearly constant down the rows.
    assert top.std() > 40
    assert np.median(top.std(axis=0)) < 0.15 * top.std()
    # The photo itself is not a top view: its stripes converge.
    assert np.median(photo[:, :, 0].astype(float).std(axis=0)) > 0.3 * photo[:, :, 0].std()


def _photo(path: Path, colour: tuple[int, int, int]) -> str:
    img = np.zeros((60, 80, 3), np.uint8)
    img[:] = colour
    img[::10] = 255
    cv2.imwrite(str(path), img)
    return str(path)


def test_photo_mosaic_uses_every_photo(tmp_path: Path) -> None:
    red = _photo(tmp_path / "red.png", (0, 0, 220))
    blue = _photo(tmp_path / "blue.png", (220, 0, 0))
    scene = build_scene(
        "tiles", BOUNDS, SURVEY, texel_m=0.01, seed=1, texture=[Path(red), Path(blue)], texture_m_per_px=0.01,
    )
    alb = scene.texture.levels[0][..., :3]
    redish = (alb[..., 0] > 2 * alb[..., 2]).mean()
    blueish = (alb[..., 2] > 2 * alb[..., 0]).mean()
    assert redish > 0.15 and blueish > 0.15  # both photos laid, 80 px x 1 cm patches
    assert scene.info["texture"] == "photo mosaic"


TINY = SynthConfig(env="underwater", terrain="tiles", frames=8, width=96, height=72, seed=2)


@pytest.mark.parametrize(("pattern", "heading"), [("reverse", 180.0), ("cross", 90.0)])
def test_mission_patterns_reverse_or_cross_and_aim_at_the_survey(pattern: str, heading: float) -> None:
    cfg = dataclasses.replace(
        TINY, frames=30, mission_pattern=pattern, mission_heading_deg=heading, mission_tilt_deg=30.0,
        map_altitude_m=1.2, mission_altitude_m=1.8, survey_lanes=3,
    )
    plan = plan_simulation(cfg)
    t = plan.mission_times_s
    v_map = plan.map_traj.velocities_xyz(plan.map_times_s)[:, :2]
    v_mis = plan.mission_traj.velocities_xyz(t)[:, :2]
    if pattern == "reverse":
        # The mission starts where the survey ended and flies its first leg the other way.
        end = plan.map_traj.positions_xyz(plan.map_times_s[-1])[0, :2]
        look = plan.mission_traj.positions_xyz(t[0])[0, :2] + 1.8 * np.tan(np.radians(30.0)) * np.array([-1.0, 0.0])
        assert np.linalg.norm(look - end) < 0.4
        assert float(v_mis[:3, 0].mean()) * float(v_map[-3:, 0].mean()) < 0
    else:
        # Most of the way the mission moves across the survey's lanes (along y), back and forth.
        assert np.median(np.abs(v_mis[:, 1]) / np.linalg.norm(v_mis, axis=1)) > 0.9
        assert (np.diff(np.sign(v_mis[:, 1])) != 0).sum() >= 2
    # Aimed: the ground points on the mission's optical axes lie over the surveyed block.
    poses = plan.mission_poses()
    ground = np.array([p.translation[:2] + p.rotation[:2, 2] * p.translation[2] / -p.rotation[2, 2] for p in poses])
    centres = np.array([p.translation[:2] for p in plan.map_poses()])
    lo, hi = centres.min(axis=0) - 0.5, centres.max(axis=0) + 0.5
    inside = ((ground >= lo) & (ground <= hi)).all(axis=1)
    assert inside.mean() > 0.9


def test_mission_coverage_counts_what_the_survey_saw() -> None:
    cfg = dataclasses.replace(TINY, frames=20, mission_pattern="reverse", mission_heading_deg=180.0, map_altitude_m=1.2, mission_altitude_m=1.5)
    plan = plan_simulation(cfg)
    scene = build_site(plan)
    cov = mission_coverage(scene, plan.camera, plan.map_poses(), plan.mission_poses(), cols=8, rows=6)
    assert cov.shape == (20,) and np.median(cov) > 0.6
    far = [dataclasses.replace(p, translation=p.translation + np.array([50.0, 0.0, 0.0])) for p in plan.map_poses()]
    assert mission_coverage(scene, plan.camera, far, plan.mission_poses()[:3], cols=8, rows=6).max() == 0.0


def test_cameras_too_close_to_the_terrain_are_refused(tmp_path: Path) -> None:
    cfg = dataclasses.replace(TINY, env="planetary", terrain="rubble", frames=20, relief=5.0, map_altitude_m=0.8, mission_altitude_m=0.8)
    with pytest.raises(SynthError, match="above the terrain"):
        simulate(cfg, tmp_path / "sim")
    assert not (tmp_path / "sim").exists()


def test_config_with_photos_round_trips_through_json(tmp_path: Path) -> None:
    a = _photo(tmp_path / "a.png", (10, 200, 10))
    b = _photo(tmp_path / "b.png", (200, 10, 10))
    cfg = dataclasses.replace(TINY, texture=(a, b), texture_oblique=(55.0, 18.0), texture_crop=(0.0, 0.2, 1.0, 1.0))
    back = SynthConfig.from_dict(json.loads(json.dumps(cfg.as_dict())))
    assert back == cfg and back.digest() == cfg.digest()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"terrain": "lava"}, "unknown terrain"),
        ({"relief": 9.0}, "relief"),
        ({"boulders": -1.0}, "boulders"),
        ({"mission_pattern": "spiral"}, "unknown mission pattern"),
        ({"texture_crop": (0.5, 0.0, 0.2, 1.0)}, "texture_crop"),
        ({"texture_oblique": (55.0, 0.0)}, "texture_oblique"),
    ],
)
def test_bad_ground_options_are_synth_errors(change: dict[str, object], message: str) -> None:
    with pytest.raises(SynthError, match=message):
        dataclasses.replace(TINY, **change).validate()  # type: ignore[arg-type]


def test_cli_takes_the_ground_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _photo(tmp_path / "a.png", (10, 200, 10))
    b = _photo(tmp_path / "b.png", (200, 10, 10))
    out = tmp_path / "sim"
    rc = main([
        "synth", "--out", str(out), "--frames", "3", "--size", "96x72", "--terrain", "tiles", "--texture", a, b,
        "--texture-scale", "0.005", "--texture-oblique", "60,30", "--mission-pattern", "cross",
        "--mission-heading", "90", "--map-altitude", "1.2", "--mission-altitude", "1.6", "--mission-tilt", "25", "-q",
    ])
    assert rc == 0
    record = json.loads((out / "scene.json").read_text())
    assert record["config"]["terrain"] == "tiles" and record["config"]["mission_pattern"] == "cross"
    assert record["config"]["texture"] == [a, b] and record["site"]["texture"] == "photo mosaic"
    assert all(r is not None and 1.0 < r < 3.0 for r in record["mission"]["optical_axis_range_m"])
    capsys.readouterr()
    assert main(["synth", "--out", str(tmp_path / "x"), "--texture-oblique", "60"]) == 1
    err = capsys.readouterr().err
    assert "bad --texture-oblique" in err and len(err.strip().splitlines()) == 1
