"""simulate(): fixed output names, every container readable, GT consistent everywhere,
deterministic, work skipped when done, bad input as one-line errors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from logproc.cli import main
from logproc.errors import SynthError
from logproc.geometry import rotation_error_deg, translation_error
from logproc.io.pose_files import read_tum
from logproc.io.recording import open_recording
from logproc.synth import (
    FORMATS,
    TOPICS,
    SynthConfig,
    SynthOutput,
    SynthPlan,
    load_config,
    load_scene,
    simulate,
)
from logproc.synth.mission import MAP_EPOCH_NS, MISSION_EPOCH_NS

TINY = SynthConfig(env="underwater", frames=4, width=160, height=120, seed=11)


def test_outputs_have_the_fixed_names(small_sim: SynthOutput) -> None:
    names = sorted(p.name for p in small_sim.out_dir.iterdir())
    assert names == ["map.mcap", "map_gt.tum", "mission.mcap", "mission_gt.mcap", "mission_gt.tum", "scene.json"]


def test_map_recording_holds_images_intrinsics_and_gt(small_sim: SynthOutput, small_plan: SynthPlan) -> None:
    with open_recording(small_sim.map_path) as rec:
        topics = {t.name: t for t in rec.topics()}
        assert set(topics) == {"/camera/image/compressed", "/camera/camera_info", "/gt/camera_pose"}
        frames = list(rec.frames())
        poses = list(rec.poses())
        cam = rec.camera()
    assert len(frames) == 20 and len(poses) == 20
    assert cam.width == 320 and cam.height == 240
    assert cam.fx == pytest.approx(small_plan.camera.fx) and cam.cx == pytest.approx(159.5)
    assert frames[0].stamp_ns == MAP_EPOCH_NS
    assert all(f.log_time_ns == f.stamp_ns for f in frames)
    assert [p.stamp_ns for p in poses] == [f.stamp_ns for f in frames]
    assert np.diff([f.stamp_ns for f in frames]).tolist() == [200_000_000] * 19  # 5 Hz
    assert poses[0].frame_id == "map" and frames[0].frame_id == "camera"
    for p, gt in zip(poses, small_plan.map_poses(), strict=True):
        assert translation_error(p.parent_from_child, gt) < 1e-9
        assert rotation_error_deg(p.parent_from_child, gt) < 1e-5  # arccos noise floor
    assert frames[3].rgb().shape == (240, 320, 3)


def test_mission_recording_has_imu_and_no_poses(small_sim: SynthOutput, small_plan: SynthPlan) -> None:
    with open_recording(small_sim.mission_path) as rec:
        topics = {t.name for t in rec.topics()}
        frames = list(rec.frames())
        imu = list(rec.imu())
    assert topics == {"/camera/image/compressed", "/camera/camera_info", "/imu/data"}
    assert frames[0].stamp_ns == MISSION_EPOCH_NS
    assert len(imu) == len(small_plan.imu_times_s) == 381  # 3.8 s at 100 Hz, both ends
    imu_stamps = {s.stamp_ns for s in imu}
    assert all(f.stamp_ns in imu_stamps for f in frames)  # time-aligned with the camera
    assert imu[0].frame_id == "camera"
    np.testing.assert_allclose(imu[5].angular_velocity_xyz, small_sim.imu[5].angular_velocity_xyz)
    # Mostly gravity along the (down-looking) optical axis.
    acc = np.array([s.linear_acceleration_xyz for s in imu])
    assert np.median(acc[:, 2]) == pytest.approx(-9.81, abs=0.3)


def test_tum_files_and_gt_recording_agree(small_sim: SynthOutput) -> None:
    for tum, samples in ((small_sim.map_gt_tum, small_sim.map_gt), (small_sim.mission_gt_tum, small_sim.mission_gt)):
        rows = read_tum(tum)
        assert [r.stamp_ns for r in rows] == [s.stamp_ns for s in samples]
        for r, s in zip(rows, samples, strict=True):
            assert translation_error(r.parent_from_child, s.parent_from_child) < 1e-12
            assert rotation_error_deg(r.parent_from_child, s.parent_from_child) < 1e-5
    with open_recording(small_sim.mission_gt_path) as rec:
        recorded = list(rec.poses())
    assert [p.stamp_ns for p in recorded] == [s.stamp_ns for s in small_sim.mission_gt]


def test_scene_json_records_config_and_no_clock(small_sim: SynthOutput) -> None:
    record = json.loads(small_sim.scene_json.read_text())
    assert record["seed"] == 3 and record["strength"] == 1.0
    assert record["camera"]["fx"] == pytest.approx(small_sim.camera.fx)
    assert {"logproc", "numpy", "opencv-python-headless", "numba"} <= set(record["versions"])
    assert load_config(small_sim.out_dir) == SynthConfig(env="underwater", frames=20, width=320, height=240, seed=3)
    text = small_sim.scene_json.read_text()
    assert "time.time" not in text and "date" not in text.lower()


def test_recorded_frames_triangulate_with_the_recorded_gt(small_sim: SynthOutput) -> None:
    """End to end: decoded JPEG frames (default strength) + poses read back from the map."""
    with open_recording(small_sim.map_path) as rec:
        frames = list(rec.frames())
        poses = list(rec.poses())
        K = rec.camera().K
    sift = cv2.SIFT_create(nfeatures=1500)
    clahe = cv2.createCLAHE(clipLimit=3.0, tileGridSize=(4, 4))  # the water flattens contrast
    a, b = clahe.apply(frames[4].gray()), clahe.apply(frames[5].gray())
    ka, da = sift.detectAndCompute(a, None)
    kb, db = sift.detectAndCompute(b, None)
    good = [m for m, n in cv2.BFMatcher().knnMatch(da, db, k=2) if m.distance < 0.75 * n.distance]
    pa = np.float64([ka[m.queryIdx].pt for m in good])
    pb = np.float64([kb[m.trainIdx].pt for m in good])
    Ps = []
    for p in (poses[4], poses[5]):
        cw = p.parent_from_child.inverse()
        Ps.append(K @ np.hstack([cw.rotation, cw.translation[:, None]]))
    X = cv2.triangulatePoints(Ps[0], Ps[1], pa.T, pb.T)
    X = X[:3] / X[3]
    errs = []
    for P, pix in zip(Ps, (pa, pb), strict=True):
        proj = P @ np.vstack([X, np.ones(X.shape[1])])
        errs.append(np.linalg.norm((proj[:2] / proj[2]).T - pix, axis=1))
    err = np.maximum(*errs)
    assert len(err) > 30
    assert np.median(err) < 0.5


def test_simulation_is_deterministic(tmp_path: Path) -> None:
    a = simulate(TINY, tmp_path / "a")
    b = simulate(TINY, tmp_path / "b")
    for name in ("scene.json", "map_gt.tum", "mission_gt.tum", "mission.mcap", "map.mcap"):
        assert (a.out_dir / name).read_bytes() == (b.out_dir / name).read_bytes(), name
    c = simulate(dataclasses.replace(TINY, seed=12), tmp_path / "c")
    assert (c.out_dir / "map.mcap").read_bytes() != (a.out_dir / "map.mcap").read_bytes()


def test_work_already_done_is_skipped(tmp_path: Path) -> None:
    first = simulate(TINY, tmp_path)
    stamp = first.map_path.stat().st_mtime_ns
    again = simulate(TINY, tmp_path)
    assert again.skipped and first.map_path.stat().st_mtime_ns == stamp
    assert [s.stamp_ns for s in again.mission_gt] == [s.stamp_ns for s in first.mission_gt]
    redo = simulate(TINY, tmp_path, overwrite=True)
    assert not redo.skipped
    changed = simulate(dataclasses.replace(TINY, strength=0.5), tmp_path)
    assert not changed.skipped


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_is_readable(fmt: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = simulate(dataclasses.replace(TINY, fmt=fmt), tmp_path)
    # `logproc info --check` (the io helper's) reads all three recordings cleanly.
    for path, stream in ((out.map_path, "poses"), (out.mission_path, "imu"), (out.mission_gt_path, "poses")):
        capsys.readouterr()
        check = ["--check"] if path != out.mission_gt_path else []  # --check decodes camera frames
        assert main(["info", str(path), *check, "--json", "-q"]) == 0
        info = json.loads(capsys.readouterr().out)
        assert info["warnings"] == [] and info.get("report", {}).get("corrupt_frames", 0) == 0
        assert info["detected"][stream], (path, stream)
        if path != out.mission_gt_path:
            assert info["detected"]["camera"] == TOPICS[fmt].image and info["decoded_frames"] == 4
    ext = {"mcap-ros2": ".mcap", "mcap-protobuf": ".mcap", "bag1": ".bag", "bag2": ""}[fmt]
    assert out.map_path.name == f"map{ext}" and out.mission_path.exists() and out.mission_gt_path.exists()
    topics = TOPICS[fmt]
    with open_recording(out.map_path) as rec:
        names = {t.name for t in rec.topics()}
        assert {topics.image, topics.camera_info, topics.gt_pose} <= names
        assert len(list(rec.frames())) == 4
        assert len(list(rec.poses())) == 4
    with open_recording(out.mission_path) as rec:
        assert topics.gt_pose not in {t.name for t in rec.topics()}
        assert len(list(rec.imu())) == 61
        assert rec.camera().width == 160
    with open_recording(out.mission_gt_path) as rec:
        assert len(list(rec.poses())) == 4


def test_load_scene_rebuilds_the_geometry(small_sim: SynthOutput) -> None:
    scene = load_scene(small_sim.out_dir)
    pts = np.array([[p.parent_from_child.translation[0], p.parent_from_child.translation[1]] for p in small_sim.map_gt])
    h = scene.height_at(pts)
    assert np.isfinite(h).all()
    # The cameras fly at the planned altitude above the terrain's mean level.
    alt = np.array([p.parent_from_child.translation[2] for p in small_sim.map_gt])
    assert np.median(alt) == pytest.approx(2.0, abs=0.1)
    assert (alt - h > 1.2).all()


def test_texture_photo_replaces_the_albedo(tmp_path: Path) -> None:
    photo = np.zeros((64, 64, 3), np.uint8)
    photo[:, :, 2] = 230  # red in BGR
    photo[::8, :, 1] = 200
    path = tmp_path / "red.png"
    cv2.imwrite(str(path), photo)
    out = simulate(dataclasses.replace(TINY, texture=str(path), strength=0.0), tmp_path / "sim")
    with open_recording(out.map_path) as rec:
        img = next(iter(rec.frames())).rgb().astype(float)
    assert img[..., 0].mean() > 2 * img[..., 2].mean()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"env": "lava"}, "unknown environment"),
        ({"fmt": "zip"}, "unknown format"),
        ({"frames": 1}, "at least 2 frames"),
        ({"rate_hz": 50.0}, "outside 5-20 Hz"),
        ({"strength": -1.0}, "strength"),
        ({"strength_variation": 2.0}, "strength_variation"),
        ({"texture": "/nonexistent/photo.png"}, "texture image not found"),
    ],
)
def test_bad_config_is_a_synth_error(change: dict[str, object], message: str, tmp_path: Path) -> None:
    with pytest.raises(SynthError, match=message):
        simulate(dataclasses.replace(TINY, **change), tmp_path)  # type: ignore[arg-type]
    assert not any(tmp_path.iterdir())  # nothing written


def test_mission_strength_can_vary_smoothly() -> None:
    cfg = dataclasses.replace(TINY, frames=60, strength=1.0, strength_variation=0.8)
    s = cfg.mission_strengths()
    assert s.shape == (60,) and s.min() >= 0.2 - 1e-9 and s.max() <= 1.8 + 1e-9
    assert s.max() - s.min() > 0.8  # it does vary ...
    assert np.abs(np.diff(s)).max() < 0.5  # ... smoothly, frame to frame
    np.testing.assert_array_equal(s, cfg.mission_strengths())  # seeded
    np.testing.assert_array_equal(TINY.mission_strengths(), np.ones(4))  # constant by default


def test_unreadable_texture_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "not_an_image.png"
    bad.write_text("hello")
    with pytest.raises(SynthError) as info:
        simulate(dataclasses.replace(TINY, texture=str(bad)), tmp_path / "sim")
    assert str(bad) in info.value.one_line() and "cannot read" in info.value.one_line()
