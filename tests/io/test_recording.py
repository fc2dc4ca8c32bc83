"""open_recording: every container and encoding, detection, intrinsics, streams, range/decimation."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from io_fixtures import (
    CAM,
    DT,
    T0,
    Spec,
    image,
    pose,
    write_bag2_mcap_storage,
    write_json_mcap,
    write_recording,
    write_ros1_mcap,
)

from logproc.errors import RecordingError
from logproc.geometry import Camera, Pose, rotation_error_deg, translation_error
from logproc.io import RecordingWriter, open_recording, read_calibration, write_calibration
from logproc.io.images import RAW_ENCODINGS

FORMATS = ["mcap-ros2", "mcap-protobuf", "bag1", "bag2"]


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_container_reads_back(make_recording: Callable[..., Spec], fmt: str) -> None:
    spec = make_recording(fmt)
    with open_recording(spec.path) as rec:
        topics = {t.name: t for t in rec.topics()}
        assert topics["/cam/image"].count == spec.n
        assert topics["/imu"].count == 4 * spec.n
        assert topics["/imu"].msgtype == "sensor_msgs/msg/Imu"
        assert topics["/cam/image"].first_log_time_ns == T0
        assert topics["/cam/image"].last_log_time_ns == T0 + (spec.n - 1) * DT
        assert topics["/cam/image"].rate_hz == pytest.approx(10.0)
        det = rec.detected()
        assert (det.camera, det.camera_info, det.imu, det.poses) == (
            "/cam/image",
            "/cam/camera_info",
            "/imu",
            ["/gt/pose"],
        )
        assert rec.camera() == CAM
        frames = list(rec.frames())
        assert [f.index for f in frames] == list(range(spec.n))
        assert [f.stamp_ns for f in frames] == [T0 + i * DT for i in range(spec.n)]
        for i, f in enumerate(frames):
            np.testing.assert_array_equal(f.image, image(i))  # PNG: lossless
            assert f.camera == CAM and f.frame_id == "camera"
        imu = list(rec.imu())
        assert len(imu) == 4 * spec.n
        assert imu[1].angular_velocity_xyz[0] == pytest.approx(0.01)
        assert imu[0].linear_acceleration_xyz[2] == pytest.approx(9.81)
        assert imu[0].orientation_quat_xyzw is None
        poses = list(rec.poses())
        assert [p.stamp_ns for p in poses] == [f.stamp_ns for f in frames]
        for i, p in enumerate(poses):
            assert p.frame_id == "map"
            assert translation_error(p.parent_from_child, pose(i)) < 1e-9
            assert rotation_error_deg(p.parent_from_child, pose(i)) < 1e-6
        assert rec.report().warnings() == []


@pytest.mark.parametrize("fmt", ["mcap-ros2", "mcap-protobuf", "bag1"])
@pytest.mark.parametrize(
    "encoding", ["mono8", "mono16", "rgb8", "bgr8", "rgba8", "bgra8", "bayer_rggb8", "yuv422"]
)
def test_raw_image_encodings(make_recording: Callable[..., Spec], fmt: str, encoding: str) -> None:
    spec = make_recording(fmt, n=2, encoding="raw", raw_encoding=encoding, imu=False, poses=False)
    with open_recording(spec.path) as rec:
        assert rec.image_encoding("/cam/image") == encoding
        frames = list(rec.frames())
    assert len(frames) == 2
    channels = RAW_ENCODINGS[encoding][0]
    expect_shape = (48, 64) if channels == 1 and not encoding.startswith("bayer") else (48, 64, 3)
    assert frames[1].image.shape == expect_shape
    if encoding in ("rgb8", "bgr8", "rgba8", "bgra8"):
        np.testing.assert_array_equal(frames[1].image, image(1))
    else:  # lossy conversions (gray, demosaicing, chroma subsampling): close in the mean
        ref = image(1).astype(float)
        ref = ref if len(expect_shape) == 3 else ref @ np.array([0.299, 0.587, 0.114])
        assert np.abs(frames[1].image.astype(float) - ref).mean() < 6.0


def test_jpeg_mono_and_colour(make_recording: Callable[..., Spec], tmp_path: Path) -> None:
    spec = make_recording("mcap-ros2", n=2, encoding="jpeg", imu=False, poses=False)
    with open_recording(spec.path) as rec:
        frames = list(rec.frames())
    assert frames[0].image.shape == (48, 64, 3)
    assert np.abs(frames[0].image.astype(int) - image(0).astype(int)).mean() < 4
    path = tmp_path / "mono.mcap"
    with RecordingWriter(path, "mcap-ros2") as w:
        w.write_image("/cam", T0, T0, image(0)[:, :, 1].copy(), "camera", encoding="jpeg")
    with open_recording(path) as rec:
        (frame,) = list(rec.frames())
    assert frame.image.shape == (48, 64)  # a mono JPEG stays mono


def test_ros1_encoded_mcap(tmp_path: Path) -> None:
    path = tmp_path / "ros1.mcap"
    write_ros1_mcap(path)
    with open_recording(path) as rec:
        t = {x.name: x for x in rec.topics()}
        assert t["/cam/image/compressed"].msgtype == "sensor_msgs/msg/CompressedImage"
        assert t["/cam/image/compressed"].encoding == "ros1"
        assert rec.camera() == CAM
        frames = list(rec.frames())
    assert len(frames) == 4
    np.testing.assert_array_equal(frames[2].image, image(2))
    assert frames[2].stamp_ns == T0 + 2 * DT


def test_json_encoded_mcap(tmp_path: Path) -> None:
    path = tmp_path / "json.mcap"
    write_json_mcap(path)
    with open_recording(path) as rec:
        assert rec.detected().camera_info == "/cam/calibration"
        assert rec.camera() == CAM
        frames = list(rec.frames())
        poses = list(rec.poses())
    np.testing.assert_array_equal(frames[3].image, image(3))
    assert frames[3].stamp_ns == T0 + 3 * DT
    assert translation_error(poses[3].parent_from_child, pose(3)) < 1e-9


def test_ros2_bag_with_mcap_storage(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    write_bag2_mcap_storage(path)
    with open_recording(path) as rec:
        assert rec.kind == "bag2"
        frames = list(rec.frames())
    assert [f.stamp_ns for f in frames] == [T0 + i * DT for i in range(4)]
    np.testing.assert_array_equal(frames[1].image, image(1))


def test_db3_file_and_metadata_yaml_open_the_folder(make_recording: Callable[..., Spec]) -> None:
    spec = make_recording("bag2", n=2)
    for p in (spec.path / "metadata.yaml", spec.path / "rec.db3"):
        with open_recording(p) as rec:
            assert rec.path == spec.path


def test_time_range_and_decimation(make_recording: Callable[..., Spec]) -> None:
    spec = make_recording("mcap-ros2", n=10, imu=False)
    start, end = T0 + 2 * DT, T0 + 8 * DT
    with open_recording(spec.path, start_ns=start, end_ns=end) as rec:
        frames = list(rec.frames())
        poses = list(rec.poses())
    assert [f.stamp_ns for f in frames] == [T0 + i * DT for i in range(2, 8)]
    assert len(poses) == 6
    with open_recording(spec.path, every_nth=3) as rec:
        frames = list(rec.frames())
        assert rec.report().decimated_frames == 6
    assert [f.stamp_ns for f in frames] == [T0 + i * DT for i in (0, 3, 6, 9)]
    assert [f.index for f in frames] == [0, 1, 2, 3]
    with open_recording(spec.path, max_rate_hz=4.0) as rec:  # 10 Hz -> every 250 ms
        frames = list(rec.frames())
    assert [f.stamp_ns for f in frames] == [T0 + i * DT for i in (0, 3, 6, 9)]
    with open_recording(spec.path, max_rate_hz=10.0) as rec:
        assert len(list(rec.frames())) == 10


def test_calibration_file_wins(make_recording: Callable[..., Spec], tmp_path: Path) -> None:
    other = Camera(64, 48, 40.0, 40.0, 32.0, 24.0)
    calib = tmp_path / "cam.yaml"
    write_calibration(calib, other)
    assert read_calibration(calib) == other
    spec = make_recording("mcap-ros2", n=2, imu=False, poses=False)
    with open_recording(spec.path, calibration_file=calib) as rec:
        assert rec.camera() == other
        assert all(f.camera == other for f in rec.frames())


def test_camera_info_changes_midway(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    cam2 = Camera(64, 48, 60.0, 60.0, 31.5, 23.5)
    with RecordingWriter(path, "mcap-ros2") as w:
        for i in range(4):
            t = T0 + i * DT
            w.write_camera_info("/c/camera_info", t, t, CAM if i < 2 else cam2, "camera")
            w.write_image("/c/image", t, t, image(i), "camera", encoding="png")
    with open_recording(path) as rec:
        cams = [f.camera for f in rec.frames()]
    assert cams == [CAM, CAM, cam2, cam2]


def test_tf_pair_through_chain_and_static(make_recording: Callable[..., Spec]) -> None:
    for fmt, ext in (("mcap-ros2", ".mcap"), ("bag1", ".bag"), ("mcap-protobuf", ".mcap")):
        spec = make_recording(fmt, n=5, imu=False, poses=False, tf=True, name=f"tf-{fmt}{ext}")
        offset = Pose(np.eye(3), np.array([0.0, 0.0, 0.5]))
        with open_recording(spec.path, tf_frames=("odom", "camera")) as rec:
            got = list(rec.poses())
        assert len(got) == 5
        for i, s in enumerate(got):
            assert (s.frame_id, s.child_frame_id) == ("odom", "camera")
            expected = pose(i) @ offset
            assert translation_error(s.parent_from_child, expected) < 1e-9
        with open_recording(spec.path, tf_frames=("camera", "odom")) as rec:
            inv = list(rec.poses())
        assert translation_error(inv[2].parent_from_child, (pose(2) @ offset).inverse()) < 1e-9
        with open_recording(spec.path, tf_frames=("base", "camera")) as rec:
            static = list(rec.poses())
        assert len(static) == 1 and translation_error(static[0].parent_from_child, offset) < 1e-12


def test_other_pose_types(tmp_path: Path) -> None:
    path = tmp_path / "poses.mcap"
    with RecordingWriter(path, "mcap-ros2") as w:
        t = w.types
        for i in range(3):
            ts = T0 + i * DT
            hdr = w._header(ts, "odom", "/x")
            p = pose(i)
            from logproc.io import _ros

            cov = np.zeros(36)
            w.write_ros(
                "/odom",
                "nav_msgs/msg/Odometry",
                t["nav_msgs/msg/Odometry"](
                    header=hdr,
                    child_frame_id="base",
                    pose=t["geometry_msgs/msg/PoseWithCovariance"](
                        pose=_ros.ros_pose(2, p), covariance=cov
                    ),
                    twist=t["geometry_msgs/msg/TwistWithCovariance"](
                        twist=t["geometry_msgs/msg/Twist"](
                            linear=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                            angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                        ),
                        covariance=cov,
                    ),
                ),
                ts,
            )
            w.write_ros(
                "/amcl",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                t["geometry_msgs/msg/PoseWithCovarianceStamped"](
                    header=hdr,
                    pose=t["geometry_msgs/msg/PoseWithCovariance"](
                        pose=_ros.ros_pose(2, p), covariance=cov
                    ),
                ),
                ts,
            )
    with (
        open_recording(path) as rec,
        pytest.raises(RecordingError, match="several pose topics: /amcl, /odom"),
    ):
        list(rec.poses())
    for topic in ("/odom", "/amcl"):
        with open_recording(path, pose_topic=topic) as rec:
            got = list(rec.poses())
        assert len(got) == 3
        assert translation_error(got[2].parent_from_child, pose(2)) < 1e-9
        assert got[0].child_frame_id == ("base" if topic == "/odom" else "")


def test_foxglove_poses_in_frame_and_frame_transform(tmp_path: Path) -> None:
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame

    from logproc.io.writer import _pb_pose, _pb_quat, _pb_time, _pb_vector

    path = tmp_path / "fox.mcap"
    with RecordingWriter(path, "mcap-protobuf") as w:
        for i in range(3):
            ts = T0 + i * DT
            w.write_protobuf(
                "/path",
                PosesInFrame(
                    timestamp=_pb_time(ts),
                    frame_id="map",
                    poses=[_pb_pose(pose(0)), _pb_pose(pose(i))],
                ),
                ts,
            )
            w.write_protobuf(
                "/ft",
                FrameTransform(
                    timestamp=_pb_time(ts),
                    parent_frame_id="map",
                    child_frame_id="cam",
                    translation=_pb_vector(pose(i)),
                    rotation=_pb_quat(pose(i)),
                ),
                ts,
            )
    with open_recording(path, pose_topic="/path") as rec:
        got = list(rec.poses())
    assert translation_error(got[2].parent_from_child, pose(2)) < 1e-9  # the newest pose
    with open_recording(path, tf_frames=("map", "cam")) as rec:
        got = list(rec.poses())
    assert len(got) == 3 and translation_error(got[1].parent_from_child, pose(1)) < 1e-9


def test_raw_messages_are_the_stored_bytes(make_recording: Callable[..., Spec]) -> None:
    spec = make_recording("mcap-ros2", n=3)
    from mcap.reader import make_reader

    with spec.path.open("rb") as f:
        expected = [
            (c.topic, m.data, m.log_time, m.publish_time)
            for _s, c, m in make_reader(f).iter_messages()
        ]
    with open_recording(spec.path) as rec:
        got = [(m.topic, m.data, m.log_time_ns, m.publish_time_ns) for m in rec.raw_messages()]
    assert sorted(got) == sorted(expected)
    assert [g[2] for g in got] == sorted(g[2] for g in got)  # log_time order


def test_metadata_records(make_recording: Callable[..., Spec]) -> None:
    for fmt, name in (("mcap-ros2", "m.mcap"), ("bag2", "m-bag")):
        spec = make_recording(fmt, n=1, name=name)
        with open_recording(spec.path) as rec:
            assert rec.metadata()["logproc"]["format"] == fmt


def test_pose_samples_round_trip_every_writer_format(tmp_path: Path) -> None:
    for fmt in FORMATS:
        name = {"bag1": "p.bag", "bag2": "p-bag2"}.get(fmt, f"p-{fmt}.mcap")
        path = write_recording(tmp_path / name, fmt, n=3, imu=False).path
        with open_recording(path) as rec:
            got = [p.parent_from_child for p in rec.poses()]
        assert all(translation_error(g, pose(i)) < 1e-9 for i, g in enumerate(got))
