"""Results MCAP round trip (logproc, rosbags, mcap library, export) and the pose file formats."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from io_fixtures import DT, T0, Spec, pose

from logproc.cli import main
from logproc.errors import RecordingError, WriterError
from logproc.geometry import rotation_error_deg, translation_error
from logproc.io import (
    open_recording,
    read_colmap_images,
    read_csv,
    read_kitti,
    read_results,
    read_tum,
    write_colmap_images,
    write_csv,
    write_kitti,
    write_results,
    write_tum,
)
from logproc.io.pose_files import parse_seconds
from logproc.records import LocalizationResult, LocalizationStatus, PoseSample


def _results(n: int = 6) -> list[LocalizationResult]:
    out = []
    for i in range(n):
        failed = i == 2
        out.append(
            LocalizationResult(
                frame_index=i,
                stamp_ns=T0 + i * DT,
                log_time_ns=T0 + i * DT,
                status=LocalizationStatus.FAILED if failed else LocalizationStatus.ANCHOR,
                num_inliers=0 if failed else 100 + i,
                num_matches=10 if failed else 200 + i,
                stage="global_match",
                world_from_cam=None if failed else pose(i),
                camera_frame_id="camera",
            )
        )
    return out


def _same_pose(a: object, b: object) -> bool:
    return translation_error(a, b) < 1e-9 and rotation_error_deg(a, b) < 1e-6  # type: ignore[arg-type]


def test_results_round_trip_logproc(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    results = _results()
    write_results(path, results, metadata={"config": {"recipe": "default"}})
    back = read_results(path)
    assert len(back) == len(results)
    for a, b in zip(results, back, strict=True):
        assert (
            a.frame_index,
            a.stamp_ns,
            a.log_time_ns,
            a.status,
            a.num_inliers,
            a.num_matches,
        ) == (b.frame_index, b.stamp_ns, b.log_time_ns, b.status, b.num_inliers, b.num_matches)
        assert b.stage == "global_match" and b.camera_frame_id == "camera"
        assert (a.world_from_cam is None) == (b.world_from_cam is None)
        if a.world_from_cam is not None:
            assert _same_pose(a.world_from_cam, b.world_from_cam)
    with open_recording(path) as rec:
        meta = rec.metadata()
        topics = {t.name: t.count for t in rec.topics()}
    assert meta["config"] == {"recipe": "default"}
    assert meta["logproc.results"]["localized"] == "5"
    assert topics == {
        "/logproc/camera_pose": 5,
        "/logproc/localization": 6,
        "/tf": 5,
        "/logproc/trajectory": 1,  # Foxglove channels (tests/io/test_results_foxglove.py)
        "/logproc/events": 1,
        "/logproc/log": 1,
    }


def test_results_read_with_rosbags_and_mcap(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    path = tmp_path / "out.mcap"
    results = _results()
    write_results(path, results)
    localized = [r for r in results if r.world_from_cam is not None]
    with AnyReader([path]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns["/logproc/localization"].msgtype == "logproc/msg/LocalizationResult"
        got = [
            reader.deserialize(raw, c.msgtype)
            for c, _t, raw in reader.messages([conns["/logproc/camera_pose"]])
        ]
        loc = [
            reader.deserialize(raw, c.msgtype)
            for c, _t, raw in reader.messages([conns["/logproc/localization"]])
        ]
    assert [m.header.frame_id for m in got] == ["map"] * 5  # type: ignore[attr-defined]
    assert [m.pose.position.x for m in got] == pytest.approx(  # type: ignore[attr-defined]
        [r.world_from_cam.translation[0] for r in localized]  # type: ignore[union-attr]
    )
    assert [m.status_name for m in loc] == [r.status.value for r in results]  # type: ignore[attr-defined]
    assert loc[0].STATUS_ANCHOR == 1  # type: ignore[attr-defined]  # constants from schemas/
    with path.open("rb") as f:
        reader2 = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader2.get_header().profile == "ros2"
        rows = [(c.topic, m.log_time, d) for _s, c, m, d in reader2.iter_decoded_messages()]
    tf = [d for t, _lt, d in rows if t == "/tf"]
    assert [x.transforms[0].child_frame_id for x in tf] == ["camera"] * 5
    assert [x.transforms[0].header.frame_id for x in tf] == ["map"] * 5
    poses = [(lt, d) for t, lt, d in rows if t == "/logproc/camera_pose"]
    assert [lt for lt, _d in poses] == [r.log_time_ns for r in localized]
    assert [d.header.stamp.sec * 10**9 + d.header.stamp.nanosec for _lt, d in poses] == [
        r.stamp_ns for r in localized
    ]


def test_export_gives_back_the_poses(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    results = _results()
    write_results(path, results)
    localized = [r for r in results if r.world_from_cam is not None]
    for fmt in ("tum", "kitti", "colmap", "csv"):
        out = tmp_path / f"poses.{fmt}"
        assert (
            main(
                [
                    "export",
                    str(path),
                    "--topic",
                    "/logproc/camera_pose",
                    "--format",
                    fmt,
                    "-o",
                    str(out),
                    "-q",
                ]
            )
            == 0
        )
        if fmt == "tum":
            back = read_tum(out)
        elif fmt == "kitti":
            back = read_kitti(out, times_path=f"{out}.times.txt")
        elif fmt == "colmap":
            back = [s for _name, s in read_colmap_images(out)]
        else:
            back = read_csv(out)
        assert [s.stamp_ns for s in back] == [r.stamp_ns for r in localized]
        for s, r in zip(back, localized, strict=True):
            assert _same_pose(s.parent_from_child, r.world_from_cam)


def test_copy_through_keeps_every_input_message(
    make_recording: Callable[..., Spec], tmp_path: Path
) -> None:
    spec = make_recording("mcap-ros2", n=6)
    out = tmp_path / "annotated.mcap"
    with open_recording(spec.path) as rec:
        before = [
            (
                m.topic,
                m.data,
                m.log_time_ns,
                m.publish_time_ns,
                m.channel.schema_name,
                m.channel.schema_encoding,
                m.channel.message_encoding,
            )
            for m in rec.raw_messages()
        ]
        write_results(out, _results(), copy_input=rec)
        with pytest.raises(WriterError, match="overwrite the input"):
            write_results(spec.path, _results(), copy_input=rec)
    with open_recording(out) as rec:
        after = [
            (
                m.topic,
                m.data,
                m.log_time_ns,
                m.publish_time_ns,
                m.channel.schema_name,
                m.channel.schema_encoding,
                m.channel.message_encoding,
            )
            for m in rec.raw_messages()
            if not m.topic.startswith(("/logproc", "/tf"))
        ]
        assert len(list(rec.frames())) == 6  # the annotated recording still plays as the input
    assert sorted(after) == sorted(before)
    assert len(read_results(out)) == 6


def test_copy_through_of_a_ros1_bag(make_recording: Callable[..., Spec], tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    spec = make_recording("bag1", n=3, imu=False)
    out = tmp_path / "annotated.mcap"
    raw_out = tmp_path / "raw.mcap"
    with open_recording(spec.path) as rec:
        frames_in = list(rec.frames())
        camera_in = rec.camera()
        write_results(out, _results(3), copy_input=rec)
        write_results(raw_out, _results(3), copy_input=rec, convert_ros1=False)
    with open_recording(out) as rec:
        # ROS 1 channels became ROS 2 cdr of the ROS 2 types: same content.
        assert {t.name: t.encoding for t in rec.topics()}["/cam/image"] == "cdr"
        assert rec.camera() == camera_in
        frames = list(rec.frames())
    assert [f.stamp_ns for f in frames] == [f.stamp_ns for f in frames_in]
    np.testing.assert_array_equal(frames[2].image, frames_in[2].image)
    with AnyReader([out]) as reader:  # a ROS 2 MCAP again: rosbags reads every channel
        conn = next(c for c in reader.connections if c.topic == "/cam/camera_info")
        msg = reader.deserialize(next(reader.messages([conn]))[2], conn.msgtype)
        assert list(msg.k) == pytest.approx(list(camera_in.K.reshape(-1)))  # type: ignore[attr-defined]
    with open_recording(raw_out) as rec:
        assert {t.name: t.encoding for t in rec.topics()}["/cam/image"] == "ros1"
        assert len(list(rec.frames())) == 3


def _decode_all(path: Path) -> tuple[str, dict[str, list[object]]]:
    """The header profile and every message decoded by the mcap library (ROS 2 + protobuf)."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    out: dict[str, list[object]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders(), ProtobufDecoders()])
        profile = reader.get_header().profile
        for _s, c, _m, d in reader.iter_decoded_messages():
            out.setdefault(c.topic, []).append(d)
    return profile, out


def test_copy_through_of_a_protobuf_mcap_says_no_profile(
    make_recording: Callable[..., Spec], tmp_path: Path
) -> None:
    from rosbags.highlevel import AnyReader, AnyReaderError

    spec = make_recording("mcap-protobuf", n=4)
    out = tmp_path / "annotated.mcap"
    with open_recording(spec.path) as rec:
        write_results(out, _results(4), copy_input=rec)
    profile, decoded = _decode_all(out)
    assert profile == ""  # protobuf and cdr channels mixed: no profile, per the MCAP spec
    assert type(decoded["/cam/image"][0]).__name__ == "CompressedImage"  # protobuf, as copied
    assert len(decoded["/cam/image"]) == 4 and len(decoded["/imu"]) == 16
    assert [m.status_name for m in decoded["/logproc/localization"]] == [  # type: ignore[attr-defined]
        r.status.value for r in _results(4)
    ]
    with pytest.raises(AnyReaderError, match="not ros2"):  # a clear refusal, no decode error
        AnyReader([out]).open()
    assert len(read_results(out)) == 4


def test_copy_through_of_ros_channels_stays_ros2(
    make_recording: Callable[..., Spec], tmp_path: Path
) -> None:
    from rosbags.highlevel import AnyReader

    spec = make_recording("mcap-ros2", n=3)
    out = tmp_path / "annotated.mcap"
    with open_recording(spec.path) as rec:
        write_results(out, _results(3), copy_input=rec)
    profile, decoded = _decode_all(out)
    assert profile == "ros2"
    with AnyReader([out]) as reader:
        counts: dict[str, int] = {}
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    assert counts == {topic: len(msgs) for topic, msgs in decoded.items()}
    assert counts["/cam/image"] == 3 and counts["/logproc/localization"] == 3


def test_a_ros2_profile_refuses_other_encodings(tmp_path: Path) -> None:
    from logproc.io import RecordingWriter

    with (
        pytest.raises(WriterError, match="ros2-profile"),
        RecordingWriter(tmp_path / "x.mcap", "mcap-ros2") as w,
    ):
        w.write_raw(
            "/a",
            schema_name="",
            schema_encoding="",
            schema_data=b"",
            message_encoding="json",
            data=b"{}",
            log_time_ns=1,
            publish_time_ns=1,
        )
    assert not (tmp_path / "x.mcap").exists()


def test_read_results_rejects_other_files(
    make_recording: Callable[..., Spec], tmp_path: Path
) -> None:
    spec = make_recording("mcap-ros2", n=1)
    with pytest.raises(RecordingError, match="not a logproc results file"):
        read_results(spec.path)
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(RecordingError, match="not a results MCAP"):
        read_results(tmp_path / "x.txt")


def _samples() -> list[PoseSample]:
    return [
        PoseSample(T0 + i * DT + 7, T0 + i * DT + 7, "map", "camera", pose(i)) for i in range(5)
    ]


def test_pose_files_round_trip(tmp_path: Path) -> None:
    samples = _samples()
    write_tum(tmp_path / "a.tum", samples)
    write_kitti(tmp_path / "a.kitti", samples, times_path=tmp_path / "times.txt")
    write_colmap_images(tmp_path / "images.txt", samples)
    write_csv(tmp_path / "a.csv", samples)
    backs = [
        read_tum(tmp_path / "a.tum"),
        read_kitti(tmp_path / "a.kitti", times_path=tmp_path / "times.txt"),
        [s for _n, s in read_colmap_images(tmp_path / "images.txt")],
        read_csv(tmp_path / "a.csv"),
    ]
    for back in backs:
        assert [s.stamp_ns for s in back] == [s.stamp_ns for s in samples]  # exact ns
        for a, b in zip(samples, back, strict=True):
            np.testing.assert_allclose(
                a.parent_from_child.matrix, b.parent_from_child.matrix, atol=1e-12
            )
    first = (tmp_path / "a.tum").read_text().split("\n")[0].split()
    assert first[0] == "1700000000.000000007"
    qx, qy, qz, qw = (float(v) for v in first[4:8])
    np.testing.assert_allclose([qx, qy, qz, qw], samples[0].parent_from_child.quat_xyzw)


def test_tum_errors_name_the_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.tum"
    bad.write_text("# header\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0\n")
    with pytest.raises(RecordingError, match="line 3: expected 8 values"):
        read_tum(bad)
    bad.write_text("1.0 0 0 0 0 0 0 0\n")
    with pytest.raises(RecordingError, match="line 1: invalid pose"):
        read_tum(bad)


def test_parse_seconds() -> None:
    assert parse_seconds("1700000000") == 1_700_000_000_000_000_000
    assert parse_seconds("1700000000.1") == 1_700_000_000_100_000_000
    assert parse_seconds("1.5e9") == 1_500_000_000_000_000_000
    with pytest.raises(ValueError):
        parse_seconds("abc")
