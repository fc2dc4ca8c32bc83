"""Poses judged against the mission's IMU: its up direction, the tilt check, the whole run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from logproc.geometry import Pose, exp_so3, translation_error
from logproc.localization.imu import imu_at_frames
from logproc.localization.imu_checks import judged_ups, tilt_deg, tilted_poses
from logproc.localization.state import FrameState
from logproc.records import ImuSample, LocalizationStatus

Z_UP = np.array([0.0, 0.0, 1.0])


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


def test_the_imu_up_averages_the_accelerations_out_and_follows_the_turns() -> None:
    """A body that turns (0.2 rad/s about a tilted axis) and sways (2 m/s², 2 s period) for
    12 s: the up of a 4 s window turned by the gyro is within 1° of gravity, a 0.25 s window's
    is not (the sway tilts it by up to ~11°)."""
    rate = np.array([0.05, 0.1, 0.2])
    samples = []
    for k in range(1201):  # 12 s at 100 Hz
        t = k * 0.01
        world_from_body = exp_so3(np.array([0.3, 0.0, 0.0])) @ exp_so3(rate * t)
        accel_world = np.array([2.0 * np.sin(np.pi * t), 0.0, 0.0])
        force = world_from_body.T @ (accel_world + 9.81 * Z_UP)
        samples.append(ImuSample(k * 10_000_000, k * 10_000_000, "imu", rate.copy(), force))
    stamps = [int(s * 1e9) for s in np.arange(4.0, 8.01, 0.25)]
    truth = [(exp_so3(np.array([0.3, 0.0, 0.0])) @ exp_so3(rate * t * 1e-9)).T @ Z_UP for t in stamps]
    long = imu_at_frames(stamps, iter(samples))
    short = imu_at_frames(stamps, iter(samples), half_window_ns=250_000_000)
    long_err = [_angle_deg(u, t) for u, t in zip(long.up, truth, strict=True) if u is not None]
    short_err = [_angle_deg(u, t) for u, t in zip(short.up, truth, strict=True) if u is not None]
    assert len(long_err) == len(stamps) == len(short_err)
    assert max(long_err) < 1.0
    assert max(short_err) > 5.0
    assert long.up_span_s[0] == pytest.approx(8.0) and short.up_span_s[0] == pytest.approx(0.5)
    assert [u is not None for u in judged_ups(short, 0.4)] == [True] * len(stamps)
    assert judged_ups(short, 1.0) == [None] * len(stamps)  # too short a span is not judged


def _state(world_from_cam: Pose, status: LocalizationStatus = LocalizationStatus.ANCHOR) -> FrameState:
    return FrameState(status=status, stage="global_match", cam_from_world=world_from_cam.inverse(), num_inliers=100)


def test_a_pose_that_leans_is_dropped_a_turned_one_is_not() -> None:
    """Gravity fixes roll and pitch, not heading: a pose pitched 15° off is caught, one turned
    180° about the vertical is not (the consensus judges that one)."""
    down = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 2.0]))  # looking straight down
    up_cam = down.rotation.T @ Z_UP
    pitched = Pose(exp_so3(np.radians(15.0) * np.array([1.0, 0.0, 0.0])) @ down.rotation, down.translation)
    turned = Pose(exp_so3(np.pi * Z_UP) @ down.rotation, down.translation + 0.5)
    states = [_state(down), _state(pitched), _state(turned), _state(pitched, LocalizationStatus.TEMPORAL), FrameState()]
    ups = [up_cam, up_cam, up_cam, up_cam, up_cam]
    assert tilt_deg(states[1], up_cam, Z_UP) == pytest.approx(15.0, abs=1e-6)
    assert tilted_poses(states, ups, Z_UP, 10.0, anchors_only=True) == [1]
    assert tilted_poses(states, ups, Z_UP, 10.0, anchors_only=False) == [1, 3]
    assert tilted_poses(states, ups, Z_UP, 20.0, anchors_only=False) == []
    assert tilted_poses(states, [None] * 5, Z_UP, 10.0, anchors_only=False) == []  # no IMU: not judged


def _localize(simulated: object, simulated_map: object, work: Path, *extra: str) -> tuple[dict[str, str], dict[str, object], list]:
    from logproc.cli import main
    from logproc.io import open_recording, read_results

    recipe = work / "recipe.toml"
    recipe.write_text(
        'extends = "default"\nname = "test"\n'
        "[features]\nmax_keypoints = 512\nresize_max = 320\n"
        "[map]\nneighbours = 6\ncovisible_pairs = 2\n"
        "[retrieval]\ntop_k = 4\nnum_clusters = 16\n"
        "[global_match]\nmin_inliers = 30\n"
    )
    out = work / "out.mcap"
    argv = ["--quiet", "localize", str(simulated.mission_path), "--map", str(simulated_map.map_dir), "-o", str(out), "--recipe", str(recipe), *extra]  # type: ignore[attr-defined]
    assert main(argv) == 0
    with open_recording(out) as rec:
        meta = rec.metadata()
    return meta["logproc.decisions"], json.loads(meta["logproc.stages"]["gravity"]), read_results(out)


def test_localize_judges_poses_by_the_missions_imu(simulated: object, simulated_map: object, tmp_path: Path) -> None:
    """The simulated mission's own IMU: the anchors it drops are the wrong ones (this texture
    repeats when turned: a turned copy can anchor a frame 100° off), every pose left is accurate
    and levelled, and the output says the checks ran. Told the IMU is mounted 30° off (--imu-extrinsic), no
    group of anchors puts the up near the ground's normal: nothing is judged by gravity, and
    the accurate anchors stay."""
    from logproc.io.extrinsics import write_extrinsic

    (tmp_path / "a").mkdir()
    decisions, report, results = _localize(simulated, simulated_map, tmp_path / "a")
    assert decisions["gravity"].startswith("on: a pose whose up leans more than 10 deg from the IMU's")
    assert "judges every pose's tilt" in decisions["imu"]
    assert decisions["gyro"].startswith("on: a pose whose rotation to the poses within 30 frames")
    assert 1 <= int(report["anchors_dropped"]) <= 3 and report["poses_dropped"] == 0  # type: ignore[call-overload]
    assert report["slope_deg"] < 3.0  # type: ignore[operator]
    assert report["levelling_up_xyz"] is not None and int(report["poses_levelled"]) >= 0.5 * len(results)  # type: ignore[call-overload]
    assert "poses_levelled" in report
    truth = {s.stamp_ns: s.parent_from_child for s in simulated.mission_gt}  # type: ignore[attr-defined]

    def accurate(results: list) -> int:
        return sum(r.world_from_cam is not None and translation_error(r.world_from_cam, truth[r.stamp_ns]) < 0.05 for r in results)

    assert accurate(results) == sum(r.world_from_cam is not None for r in results) >= 0.9 * len(results)
    tilted = tmp_path / "imu_from_cam.yaml"
    write_extrinsic(tilted, Pose(exp_so3(np.radians(30.0) * np.array([1.0, 0.0, 0.0])), np.zeros(3)))
    (tmp_path / "b").mkdir()
    _, report, results = _localize(simulated, simulated_map, tmp_path / "b", "--imu-extrinsic", str(tilted))
    assert report["up_xyz"] is None and report["anchors_dropped"] == 0 and report["poses_dropped"] == 0
    assert "poses_levelled" not in report  # no map up: nothing levelled
    anchors = [r for r in results if r.status is LocalizationStatus.ANCHOR]
    assert accurate(anchors) >= 0.75 * len(results)


def _turning_mission(n: int, bias_rad_s: float = 0.0) -> tuple[list[Pose], list[np.ndarray]]:
    """``n`` frames 0.2 s apart of a camera looking down while it turns (0.3 rad/s about the
    vertical) and moves, its world_from_cam, and the gyro's start_from_cam (with a heading bias)."""
    down = np.diag([1.0, -1.0, -1.0])
    poses, attitudes = [], []
    for k in range(n):
        t = 0.2 * k
        turn = exp_so3(np.array([0.0, 0.0, 0.3 * t]))
        poses.append(Pose(turn @ down, np.array([0.5 * t, 0.1 * t, 2.0])))
        drift = exp_so3(np.array([0.0, 0.0, bias_rad_s * t]))
        attitudes.append(down.T @ drift @ turn @ down)  # start_from_cam: cam0 -> cam_k
    return poses, attitudes


def test_the_gyro_outvotes_a_long_run_of_turned_poses() -> None:
    """Six poses in a row turned 180° about the vertical (longer than the consensus drops) among
    24 right ones: the gyro drops exactly those six; a heading bias of 0.002 rad/s drops none of
    the right ones; frames without an attitude and, with ``anchors_only``, temporal poses are
    not judged."""
    from logproc.localization.imu_checks import gyro_outliers

    poses, attitudes = _turning_mission(30)
    flip = exp_so3(np.array([0.0, 0.0, np.pi]))
    run = range(10, 16)
    states = [_state(Pose(flip @ p.rotation, p.translation) if k in run else p) for k, p in enumerate(poses)]
    assert gyro_outliers(states, attitudes, 8.0, 30, anchors_only=True) == list(run)
    assert gyro_outliers([_state(p) for p in poses], _turning_mission(30, bias_rad_s=0.002)[1], 8.0, 30, anchors_only=False) == []
    no_attitude = [None if k in run else a for k, a in enumerate(attitudes)]
    assert gyro_outliers(states, no_attitude, 8.0, 30, anchors_only=True) == []
    temporal = [_state(s.cam_from_world.inverse(), LocalizationStatus.TEMPORAL) if k in run else s for k, s in enumerate(states)]  # type: ignore[union-attr]
    assert gyro_outliers(temporal, attitudes, 8.0, 30, anchors_only=True) == []
    assert gyro_outliers(temporal, attitudes, 8.0, 30, anchors_only=False) == list(run)


def test_the_maps_up_is_the_anchors_group_nearest_the_ground_normal() -> None:
    """Sloping ground: every anchor puts the up 12° from the ground plane's normal, so that is
    the up and no anchor leans from it. A tiled floor: eleven anchors agree on an up 18° off
    (a wrong height and tilt), two near the normal: the two win. Nothing within 15°: None."""
    from logproc.localization.imu_checks import anchors_up

    down = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 2.0]))
    up_cam = down.rotation.T @ Z_UP

    def leaning(deg: float, about: np.ndarray) -> FrameState:
        return _state(Pose(exp_so3(np.radians(deg) * about) @ down.rotation, down.translation))

    x, y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    slope = [leaning(12.0 + 0.3 * k, x) for k in range(10)]
    up = anchors_up(slope, [up_cam] * 10, Z_UP, 10.0, 15.0)
    assert up is not None and 11.0 < _angle_deg(up, Z_UP) < 16.0
    assert tilted_poses(slope, [up_cam] * 10, up, 10.0, anchors_only=True) == []
    tiles = [leaning(-18.0 - 0.2 * k, x) for k in range(11)] + [leaning(0.5, y), leaning(1.3, x)]
    up = anchors_up(tiles, [up_cam] * 13, Z_UP, 10.0, 15.0)
    assert up is not None and _angle_deg(up, Z_UP) < 1.5
    assert tilted_poses(tiles, [up_cam] * 13, up, 10.0, anchors_only=True) == list(range(11))
    assert anchors_up(tiles[:11], [up_cam] * 11, Z_UP, 10.0, 15.0) is None
