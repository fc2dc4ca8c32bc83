"""Rebuilding a recording from result files: the map directory, and the result/recording
readers (stood in for by in-memory records until logproc.io's readers land)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from conftest import CAM, Mission, camera_pose, make_mission, write_reconstruction

from logproc.cli import main
from logproc.errors import LogprocError, MapError, RecordingError
from logproc.records import Frame, ImuSample
from logproc.viz import entities as ent
from logproc.viz import from_files
from logproc.viz.from_files import build_recording, load_map
from logproc.viz.log import RerunLogger
from logproc.viz.readback import read_rrd


def _sorted_rows(a: np.ndarray) -> np.ndarray:
    return a[np.lexsort(a.T[::-1])]


def _write_map_json(map_dir: Path, n: int) -> None:
    frames = [
        {
            "image_id": k + 1,
            "name": f"map_{k:03d}.png",
            "stamp_ns": 1_700_000_000_000_000_000 + k * 100_000_000,
            "log_time_ns": 1_700_000_000_000_000_000 + k * 100_000_000,
            "world_from_cam": {
                "quat_xyzw": camera_pose(k).quat_xyzw.tolist(),
                "translation_xyz": camera_pose(k).translation.tolist(),
            },
        }
        for k in range(n)
    ]
    (map_dir / "map.json").write_text(json.dumps({"frames": frames, "config": {}}))


def test_load_map_reads_reconstruction_and_map_json(tmp_path: Path) -> None:
    points, colors = write_reconstruction(tmp_path, num_points=40, num_images=5)
    _write_map_json(tmp_path, 5)
    content = load_map(tmp_path)
    np.testing.assert_allclose(_sorted_rows(content.points_xyz), _sorted_rows(points))
    assert sorted(map(tuple, content.colors_rgb.tolist())) == sorted(map(tuple, colors.tolist()))
    assert len(content.world_from_cams) == 5
    np.testing.assert_allclose(content.world_from_cams[3].translation, camera_pose(3).translation)
    assert content.stamps_ns[1] - content.stamps_ns[0] == 100_000_000


def test_load_map_without_map_json_uses_reconstruction_images(tmp_path: Path) -> None:
    write_reconstruction(tmp_path, num_points=10, num_images=4)
    content = load_map(tmp_path)
    centres = np.stack([p.translation for p in content.world_from_cams])
    np.testing.assert_allclose(centres, [camera_pose(k).translation for k in range(4)], atol=1e-9)


def test_load_map_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(MapError, match="does not exist"):
        load_map(tmp_path / "nope")
    with pytest.raises(MapError, match="neither"):
        load_map(tmp_path)
    (tmp_path / "map.json").write_text("{not json")
    with pytest.raises(MapError) as err:
        load_map(tmp_path)
    assert err.value.path == str(tmp_path / "map.json")


@dataclass
class _Recording:
    frames_: list[Frame]
    imu_: list[ImuSample]

    def frames(self) -> Iterator[Frame]:
        if not self.frames_:
            raise RecordingError("no image topic")
        yield from self.frames_

    def imu(self) -> Iterator[ImuSample]:
        yield from self.imu_


def _fake_io(monkeypatch: pytest.MonkeyPatch, mission: Mission, results_file: Path, mission_file: Path) -> None:
    """Stand-in for logproc.io's readers (read_results, open_recording, pose_files.read_tum)."""
    recordings = {
        str(results_file): _Recording([], []),  # results only: no input channels copied
        str(mission_file): _Recording(mission.frames, mission.imu),
    }
    monkeypatch.setattr(from_files, "read_result_messages", lambda path: list(reversed(mission.results)))
    monkeypatch.setattr(from_files, "open_recording", lambda path: recordings[str(path)])
    monkeypatch.setattr(from_files, "read_tum", lambda path: list(mission.gt))
    monkeypatch.setattr(from_files, "read_annotations", lambda path: {})


def test_build_recording_matches_frames_to_results_by_stamp(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mission = make_mission()
    # The run processed every second frame: the other frames have no result and are skipped.
    mission.results = [r for r in mission.results if r.frame_index % 2 == 0]
    results_file, mission_file = tmp_path / "out.mcap", tmp_path / "mission.mcap"
    _fake_io(monkeypatch, mission, results_file, mission_file)
    write_reconstruction(tmp_path / "map", num_points=30)
    rrd = tmp_path / "view.rrd"
    with RerunLogger(rrd_path=rrd) as logger:
        counts = build_recording(
            logger, results_file, map_dir=tmp_path / "map", gt_path=tmp_path / "gt.tum",
            imu_from=mission_file, quiet=True,
        )
    assert counts.results == len(mission.results) == counts.frames_with_image
    assert (counts.map_points, counts.imu_samples, counts.gt_poses) == (30, len(mission.imu), len(mission.gt))
    summary = read_rrd(rrd)
    assert summary.times(ent.IMAGE, ent.FRAME, "EncodedImage:blob") == [0, 2, 4, 6]
    assert summary.entities[ent.STATS_INLIERS].temporal_rows == len(mission.results)
    assert summary.entities[ent.IMU_GYRO].temporal_rows == len(mission.imu)
    assert summary.array(ent.MAP_POINTS, "Points3D:positions").shape == (30, 3)


def test_build_recording_without_images_still_moves_the_camera(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mission = make_mission()
    results_file, mission_file = tmp_path / "out.mcap", tmp_path / "mission.mcap"
    _fake_io(monkeypatch, mission, results_file, mission_file)
    rrd = tmp_path / "view.rrd"
    with RerunLogger(rrd_path=rrd) as logger:
        counts = build_recording(logger, results_file, quiet=True)
    assert counts.frames_with_image == 0
    summary = read_rrd(rrd)
    localized = [r.frame_index for r in mission.results if r.world_from_cam is not None]
    assert summary.times(ent.CAMERA, ent.FRAME) == localized
    assert ent.IMAGE not in summary.entities
    assert summary.entities[ent.STATUS_LOG].temporal_rows == len(mission.results)


def test_view_command_writes_an_rrd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    mission = make_mission()
    results_file, mission_file = tmp_path / "out.mcap", tmp_path / "mission.mcap"
    results_file.write_bytes(b"")
    mission_file.write_bytes(b"")
    _fake_io(monkeypatch, mission, results_file, mission_file)
    rrd = tmp_path / "out.rrd"
    code = main(["view", str(results_file), "--imu-from", str(mission_file), "--rrd", str(rrd), "--image-every", "2"])
    assert code == 0
    assert "8 results (8 with image, 0 with keypoints/matches)" in capsys.readouterr().err
    summary = read_rrd(rrd)
    assert summary.times(ent.IMAGE, ent.FRAME, "EncodedImage:blob") == [0, 2, 4, 6]
    assert summary.entities[ent.CAMERA].temporal_rows == 6


def test_view_command_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["view", str(tmp_path / "missing.mcap"), "--rrd", str(tmp_path / "x.rrd")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("logproc: error: ") and "missing.mcap" in err and "\n" not in err
    out = tmp_path / "out.mcap"
    out.write_bytes(b"")
    assert main(["view", str(out)]) == 1
    assert "--rrd FILE" in capsys.readouterr().err
    assert main(["view", str(out), "--rrd", str(out)]) == 1
    assert "overwrite" in capsys.readouterr().err
    assert main(["view", str(out), "--rrd", str(tmp_path / "x.rrd"), "--memory-limit", "huge"]) == 1
    assert "memory limit" in capsys.readouterr().err
    assert out.read_bytes() == b""  # input untouched


def _write_output_mcap(path: Path, mission: Mission) -> None:
    """An output MCAP per the contract as it was before the covariance fields (outputs of
    earlier versions must still read), with logproc's RecordingWriter."""
    from logproc.geometry import split_stamp
    from logproc.io import RecordingWriter

    schema = Path(__file__).resolve().parents[2] / "schemas" / "LocalizationResult.msg"
    text = schema.read_text()
    older = text[: text.index("# Covariance of the pose")]
    assert "covariance" not in older
    msgtype = "logproc/msg/LocalizationResult"
    with RecordingWriter(path, "mcap-ros2") as w:
        w.register_msgdef(msgtype, older)
        t = w.types
        for r in mission.results:
            sec, nanosec = split_stamp(r.stamp_ns)
            pose = r.world_from_cam
            q = pose.quat_xyzw if pose is not None else np.array([0.0, 0.0, 0.0, 1.0])
            xyz = pose.translation if pose is not None else np.zeros(3)
            msg = t[msgtype](
                header=t["std_msgs/msg/Header"](
                    stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id="map"
                ),
                status=r.status.code,
                status_name=r.status.value,
                stage=r.stage,
                frame_index=r.frame_index,
                num_inliers=r.num_inliers,
                num_matches=r.num_matches,
                has_pose=pose is not None,
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
                    orientation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
                camera_frame_id=r.camera_frame_id,
            )
            w.write_ros("/logproc/localization", msgtype, msg, r.log_time_ns)


def test_read_results_from_an_output_mcap(tmp_path: Path) -> None:
    mission = make_mission()
    out = tmp_path / "out.mcap"
    _write_output_mcap(out, mission)
    results = from_files.read_results(out)
    assert [r.frame_index for r in results] == list(range(len(mission.results)))
    for got, want in zip(results, mission.results, strict=True):
        if got.world_from_cam is not None and want.world_from_cam is not None:
            np.testing.assert_allclose(got.world_from_cam.matrix, want.world_from_cam.matrix)
        assert (got.world_from_cam is None) == (want.world_from_cam is None)
        assert (got.status, got.num_inliers, got.num_matches, got.stage) == (
            want.status, want.num_inliers, want.num_matches, want.stage
        )
        assert (got.stamp_ns, got.log_time_ns) == (want.stamp_ns, want.log_time_ns)
        assert got.covariance is None
        if want.world_from_cam is None:
            assert got.world_from_cam is None
        else:
            assert got.world_from_cam is not None
            np.testing.assert_allclose(got.world_from_cam.matrix, want.world_from_cam.matrix, atol=1e-9)
    empty = tmp_path / "empty.mcap"
    from logproc.io import RecordingWriter

    with RecordingWriter(empty, "mcap-ros2"):
        pass
    with pytest.raises(RecordingError, match="no /logproc/localization"):
        from_files.read_results(empty)


def test_gt_file_errors_name_the_line(tmp_path: Path) -> None:
    gt = tmp_path / "gt.tum"
    gt.write_text("# header\n1700000000.1 0 0 0 0 0 0 1\n1700000000.2 0 0 0 0 0\n")
    with pytest.raises(LogprocError) as err:
        from_files.read_ground_truth(gt)
    assert "gt.tum" in err.value.one_line()
    gt.write_text("1700000000.1 1 2 3 0 0 0 1\n")
    (sample,) = from_files.read_ground_truth(gt)
    assert sample.stamp_ns == 1_700_000_000_100_000_000
    np.testing.assert_allclose(sample.parent_from_child.translation, [1, 2, 3])


def test_view_shows_keypoints_inliers_matches_and_failed_stretches(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Real files end to end: a mission MCAP, an output MCAP with the annotation channels."""
    from logproc.io import RecordingWriter
    from logproc.io.results import FrameAnnotations, write_results

    mission = make_mission()
    mission_file, out, rrd = tmp_path / "mission.mcap", tmp_path / "out.mcap", tmp_path / "v.rrd"
    with RecordingWriter(mission_file, "mcap-ros2") as w:
        for f in mission.frames:
            w.write_camera_info("/cam/camera_info", f.stamp_ns, f.log_time_ns, CAM, "camera")
            w.write_image("/cam/image", f.stamp_ns, f.log_time_ns, f.image, "camera", encoding="png")
    rng = np.random.default_rng(5)
    points = {r.frame_index: rng.normal(size=(len(mission.inliers[r.frame_index]), 3)) for r in mission.results}
    notes = {
        r.frame_index: FrameAnnotations(
            mission.keypoints[r.frame_index], mission.inliers[r.frame_index], points[r.frame_index]
        )
        for r in mission.results
        if r.world_from_cam is not None
    }
    write_results(out, mission.results, annotations=notes)
    assert main(["view", str(out), "--images-from", str(mission_file), "--rrd", str(rrd)]) == 0
    assert "8 results (8 with image, 6 with keypoints/matches)" in capsys.readouterr().err
    summary = read_rrd(rrd)
    localized = sorted(notes)
    assert summary.times(ent.KEYPOINTS, ent.FRAME, "Points2D:positions") == localized
    assert summary.times(ent.INLIERS, ent.FRAME, "Points2D:positions") == localized
    assert summary.times(ent.MATCHES, ent.FRAME, "LineStrips3D:strips") == localized
    kp = summary.values(ent.KEYPOINTS, "Points2D:positions")
    first = localized[0]
    np.testing.assert_allclose(np.array(kp[0]), mission.keypoints[first] + 0.5, atol=1e-4)  # Rerun pixels
    inl = summary.values(ent.INLIERS, "Points2D:positions")
    np.testing.assert_allclose(np.array(inl[0]), mission.inliers[first] + 0.5, atol=1e-4)
    strips = np.array(summary.values(ent.MATCHES, "LineStrips3D:strips")[0], dtype=np.float64)
    centre = mission.results[first].world_from_cam.translation  # type: ignore[union-attr]
    np.testing.assert_allclose(strips[:, 0], np.broadcast_to(centre, strips[:, 0].shape), atol=1e-5)
    np.testing.assert_allclose(strips[:, 1], points[first], atol=1e-5)
    # The failed frames 0 and 4 are two stretches: one events line each, at their frame.
    assert summary.times(ent.EVENTS, ent.FRAME, "TextLog:text") == [0, 4]
    lines = summary.values(ent.EVENTS, "TextLog:text")
    assert [line[0] if isinstance(line, list) else line for line in lines][1].startswith(
        "localization failed for 1 frame(s), frame 4"
    )
