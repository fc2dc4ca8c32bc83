"""RerunLogger: write an .rrd, read it back with Rerun's own API, compare with the inputs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import CAM, Mission, camera_pose, make_mission

from logproc.errors import VizError
from logproc.records import LocalizationResult, LocalizationStatus
from logproc.viz import entities as ent
from logproc.viz.log import RerunLogger
from logproc.viz.readback import RrdSummary, read_rrd
from logproc.viz.rerun_session import check_memory_limit, grpc_url


def _translations(results: list[LocalizationResult]) -> np.ndarray:
    return np.stack([r.world_from_cam.translation for r in results if r.world_from_cam])


def _log_mission(path: Path, mission: Mission, *, image_every: int = 1, **kwargs: object) -> RrdSummary:
    map_points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    map_colors = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], dtype=np.uint8)
    map_poses = [camera_pose(k) for k in range(4)]
    with RerunLogger(rrd_path=path, image_every=image_every, **kwargs) as logger:  # type: ignore[arg-type]
        logger.log_map(map_points, map_colors, map_poses, [30, 10, 20, 0])
        for frame, result, kp, inl in zip(
            mission.frames, mission.results, mission.keypoints, mission.inliers, strict=True
        ):
            logger.log_frame(
                frame,
                result,
                keypoints_xy=kp,
                inlier_keypoints_xy=inl,
                enhanced=255 - frame.image if frame.index in (2, 3) else None,
                inlier_points_xyz=map_points if result.world_from_cam is not None else None,
            )
        logger.log_trajectory(mission.results)
        logger.log_ground_truth(mission.gt)
        logger.log_imu(mission.imu)
        logger.log_stats(mission.results)
    return read_rrd(path)


def test_rrd_round_trip_entities_counts_and_timelines(tmp_path: Path, mission: Mission) -> None:
    rrd = tmp_path / "run.rrd"
    summary = _log_mission(rrd, mission)
    n = len(mission.frames)
    localized = [r for r in mission.results if r.world_from_cam is not None]
    failed = [r for r in mission.results if r.world_from_cam is None]
    e = summary.entities

    # Rerun's own reader sees one logproc recording and the default blueprint.
    import rerun as rr

    reader = rr.chunk.RrdReader(rrd)
    assert [s.application_id for s in reader.recordings()] == ["logproc"]
    assert summary.num_blueprints >= 1
    assert not list(tmp_path.glob(".*.part")), "the temporary file was renamed"

    # Static map content.
    assert summary.array(ent.MAP_POINTS, "Points3D:positions").shape == (3, 3)
    assert summary.array(ent.MAP_POINTS, "Points3D:colors").shape == (3,)  # packed RGBA u32
    cams = summary.array(ent.MAP_CAMERAS, "Points3D:positions")
    # Ordered by stamp: stamps [30, 10, 20, 0] -> poses 3, 1, 2, 0.
    np.testing.assert_allclose(cams[:, 0], [0.3, 0.1, 0.2, 0.0], atol=1e-6)
    assert e[ent.WORLD].components == {"ViewCoordinates:xyz"}

    # Per-frame content on both timelines.
    assert e[ent.CAMERA].temporal_rows == len(localized)
    assert e[ent.CAMERA].timelines == {ent.LOG_TIME, ent.FRAME}
    assert e[ent.STATUS_LOG].temporal_rows == n
    # log_stats: one line per failed stretch (frames 0 and 4), at its frame.
    assert summary.times(ent.EVENTS, ent.FRAME, "TextLog:text") == [r.frame_index for r in failed]
    images = [row for row in summary.values(ent.IMAGE, "EncodedImage:blob")]
    assert len(images) == n
    assert len(summary.values(ent.KEYPOINTS, "Points2D:positions")) == n
    assert len(summary.values(ent.ENHANCED, "EncodedImage:blob")) == 2
    assert summary.times(ent.ENHANCED, ent.FRAME) == [2, 3]

    # Trajectory: localized points with status class ids, failed markers, broken path.
    traj = summary.array(ent.TRAJECTORY_POINTS, "Points3D:positions")
    np.testing.assert_allclose(traj, _translations(localized), atol=1e-5)
    assert summary.values(ent.TRAJECTORY_POINTS, "Points3D:class_ids")[0] == [
        r.status.code for r in localized
    ]
    assert summary.array(ent.TRAJECTORY_FAILED, "Points3D:positions").shape == (len(failed), 3)
    strips = summary.values(ent.TRAJECTORY_PATH, "LineStrips3D:strips")[0]
    # Frames 0 and 4 failed: runs [1, 4) and [5, 8) -> two strips of 3 points.
    assert [len(s) for s in strips] == [3, 3]
    (context,) = summary.values(ent.TRAJECTORY, "AnnotationContext:context")[0]
    labels = {c["class_id"]: c["class_description"]["info"]["label"] for c in context}
    assert labels == {s.code: s.value for s in LocalizationStatus}

    # GT, IMU and stats in bulk.
    assert summary.array(ent.GT_POINTS, "Points3D:positions").shape == (n, 3)
    assert e[ent.IMU_ACCEL].temporal_rows == len(mission.imu)
    assert e[ent.IMU_GYRO].temporal_rows == len(mission.imu)
    assert e[ent.IMU_ACCEL].timelines == {ent.LOG_TIME}
    accel = summary.array(ent.IMU_ACCEL, "Scalars:scalars").reshape(-1, 3)
    np.testing.assert_allclose(accel, [s.linear_acceleration_xyz for s in mission.imu])
    assert e[ent.STATS_INLIERS].temporal_rows == n
    inliers = summary.array(ent.STATS_INLIERS, "Scalars:scalars")
    assert inliers.tolist() == [float(r.num_inliers) for r in mission.results]
    status = summary.array(ent.STATS_STATUS, "Scalars:scalars")
    assert status.tolist() == [float(r.status.code) for r in mission.results]

    # Timelines span exactly the inputs: no wall clock sneaked in.
    all_log_times = [f.log_time_ns for f in mission.frames] + [s.log_time_ns for s in mission.imu]
    assert summary.timeline_ranges[ent.LOG_TIME] == (min(all_log_times), max(all_log_times))
    assert summary.timeline_ranges[ent.FRAME] == (0, n - 1)
    assert set(summary.timeline_ranges) == {ent.LOG_TIME, ent.FRAME}
    assert not any("start_time" in c for s in e.values() for c in s.components)


def test_camera_pose_pinhole_and_pixel_conventions(tmp_path: Path, mission: Mission) -> None:
    summary = _log_mission(tmp_path / "run.rrd", mission)
    localized = [r for r in mission.results if r.world_from_cam is not None]
    quats = summary.array(ent.CAMERA, "Transform3D:quaternion")
    expected = np.stack([r.world_from_cam.quat_xyzw for r in localized if r.world_from_cam])
    np.testing.assert_allclose(quats, expected, atol=1e-6)
    trans = summary.array(ent.CAMERA, "Transform3D:translation")
    np.testing.assert_allclose(trans, _translations(localized), atol=1e-6)
    # Pinhole: OpenCV K with the principal point shifted into Rerun's pixel space (+0.5).
    k_flat = np.asarray(summary.values(ent.IMAGE, "Pinhole:image_from_camera")[0], dtype=float)
    k = k_flat.reshape(3, 3).T  # stored column-major
    expected_k = np.array([[CAM.fx, 0, CAM.cx + 0.5], [0, CAM.fy, CAM.cy + 0.5], [0, 0, 1]])
    np.testing.assert_allclose(k, expected_k)
    assert summary.values(ent.IMAGE, "Pinhole:resolution")[0] == [[64.0, 48.0]]
    # The pinhole is re-logged only when its colour (status) changes: F A A T F R A T -> 7.
    assert len(summary.values(ent.IMAGE, "Pinhole:image_from_camera")) == 7
    kp = summary.values(ent.KEYPOINTS, "Points2D:positions")
    np.testing.assert_allclose(kp[0], mission.keypoints[0] + 0.5, atol=1e-4)
    inl = summary.values(ent.INLIERS, "Points2D:positions")
    assert [len(x) for x in inl] == [len(x) for x in mission.inliers]


def test_image_decimation_and_raw_images(tmp_path: Path) -> None:
    mission = make_mission()
    summary = _log_mission(tmp_path / "every3.rrd", mission, image_every=3, jpeg_quality=None)
    n = len(mission.frames)
    buffers = summary.values(ent.IMAGE, "Image:buffer")
    assert len(buffers) == math.ceil(n / 3)
    assert bytes(buffers[1][0]) == mission.frames[3].image.tobytes()  # frames 0, 3, 6
    assert not summary.values(ent.IMAGE, "EncodedImage:blob")
    # Poses are still logged for every localized frame.
    localized = sum(r.world_from_cam is not None for r in mission.results)
    assert summary.entities[ent.CAMERA].temporal_rows == localized


def test_world_up_guessed_from_map_cameras_or_given(tmp_path: Path, mission: Mission) -> None:
    # The fixture's map cameras look down at a z-up floor.
    guessed = _log_mission(tmp_path / "guess.rrd", mission)
    given = _log_mission(tmp_path / "given.rrd", mission, world_up="-y")
    (guess_xyz,) = guessed.values(ent.WORLD, "ViewCoordinates:xyz")
    (given_xyz,) = given.values(ent.WORLD, "ViewCoordinates:xyz")  # not overwritten by a guess
    import rerun as rr

    def coded(view: object) -> list[object]:
        return list(view.as_arrow_array().to_pylist())  # type: ignore[attr-defined]

    assert guess_xyz == coded(rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    assert given_xyz == coded(rr.ViewCoordinates.RIGHT_HAND_Y_DOWN)


def test_failed_frames_keep_the_last_pose_and_turn_the_frustum_red(tmp_path: Path) -> None:
    mission = make_mission()
    summary = _log_mission(tmp_path / "f.rrd", mission)
    colors = summary.values(ent.IMAGE, "Pinhole:color")
    red = ent.STATUS_COLORS[LocalizationStatus.FAILED]
    packed_red = (red[0] << 24) | (red[1] << 16) | (red[2] << 8) | 0xFF
    assert colors[0] == [packed_red]  # frame 0 failed
    assert len(colors) == 7 and colors.count([packed_red]) == 2
    assert 4 not in summary.times(ent.CAMERA, ent.FRAME)


def test_abort_leaves_no_partial_file(tmp_path: Path, mission: Mission) -> None:
    rrd = tmp_path / "x.rrd"
    with pytest.raises(RuntimeError), RerunLogger(rrd_path=rrd) as logger:
        logger.log_frame(mission.frames[0], mission.results[1])
        raise RuntimeError("boom")
    assert not rrd.exists()
    assert not list(tmp_path.iterdir())


def test_bad_options_are_viz_errors(tmp_path: Path) -> None:
    with pytest.raises(VizError, match="no sink"):
        RerunLogger()
    with pytest.raises(VizError, match="does not exist"):
        RerunLogger(rrd_path=tmp_path / "missing" / "x.rrd")
    with pytest.raises(VizError, match="image_every"):
        RerunLogger(rrd_path=tmp_path / "x.rrd", image_every=0)
    with pytest.raises(VizError, match="up axis"):
        RerunLogger(rrd_path=tmp_path / "x.rrd", world_up="up")
    with pytest.raises(VizError, match="memory limit"):
        check_memory_limit("lots")
    assert check_memory_limit("2GB") == "2GB"
    assert check_memory_limit("50%") == "50%"
    assert check_memory_limit("512 MiB") == "512MiB"
    with pytest.raises(VizError, match="colours"), RerunLogger(rrd_path=tmp_path / "y.rrd") as logger:
        logger.log_map(np.zeros((3, 3)), np.zeros((2, 3), np.uint8), [])


def test_grpc_url() -> None:
    assert grpc_url("10.0.0.2:9877") == "rerun+http://10.0.0.2:9877/proxy"
    assert grpc_url("localhost") == "rerun+http://localhost:9876/proxy"
    assert grpc_url("rerun+http://h:1/proxy") == "rerun+http://h:1/proxy"


def test_each_logger_gets_its_own_recording_unless_told(tmp_path: Path) -> None:
    for name, rid in (("a", None), ("b", None), ("c", "fixed-id")):
        with RerunLogger(rrd_path=tmp_path / f"{name}.rrd", recording_id=rid):
            pass
    ids = [read_rrd(tmp_path / f"{n}.rrd").recording_id for n in "abc"]
    assert ids[0] != ids[1]
    assert ids[2] == "fixed-id"
