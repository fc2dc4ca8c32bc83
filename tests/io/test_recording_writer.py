"""RecordingWriter: every format opens with the third-party readers; temp output + rename."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from logproc.errors import WriterError
from logproc.geometry import Camera, Pose
from logproc.io import RecordingWriter
from logproc.io.images import RAW_ENCODINGS, decode_raw, encode_raw
from logproc.records import ImuSample, PoseSample

T0 = 1_700_000_000_000_000_000
CAM = Camera(64, 48, 50.0, 51.0, 31.5, 23.5, "plumb_bob", (0.1, -0.01, 0.0, 0.0, 0.0))


def _image() -> np.ndarray:
    return (np.random.default_rng(0).random((48, 64, 3)) * 255).astype(np.uint8)


def _write(path: Path, fmt: str) -> None:
    img = _image()
    with RecordingWriter(path, fmt) as w:  # type: ignore[arg-type]
        for i in range(3):
            t = T0 + i * 100_000_000
            w.write_camera_info("/cam/camera_info", t, t, CAM, "camera")
            w.write_image("/cam/image/compressed", t, t, img, "camera")
            w.write_image("/cam/image_raw", t, t, img, "camera", encoding="raw")
            w.write_imu("/imu", ImuSample(t, t, "imu", np.zeros(3), np.array([0.0, 0.0, 9.81])))
            pose = Pose.from_quat_xyzw((0.0, 0.0, 0.6, 0.8), (1.0, 2.0, 3.0))
            w.write_pose("/gt/pose", PoseSample(t, t, "map", "camera", pose))
            w.write_tf("/tf", [PoseSample(t, t, "map", "camera", pose)])
        w.write_metadata("config", {"a": "b"})


@pytest.mark.parametrize(("fmt", "name"), [("bag1", "r.bag"), ("bag2", "r")])
def test_bags_open_with_rosbags(tmp_path: Path, fmt: str, name: str) -> None:
    from rosbags.highlevel import AnyReader

    _write(tmp_path / name, fmt)
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no temp left over
    with AnyReader([tmp_path / name]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {
            t: 3
            for t in (
                "/cam/camera_info",
                "/cam/image/compressed",
                "/cam/image_raw",
                "/imu",
                "/gt/pose",
                "/tf",
            )
        }
        conn = next(c for c in reader.connections if c.topic == "/gt/pose")
        _, stamp, raw = next(reader.messages(connections=[conn]))
        msg = reader.deserialize(raw, conn.msgtype)
        assert stamp == T0
        assert msg.header.frame_id == "map"  # type: ignore[attr-defined]
        assert msg.pose.orientation.z == pytest.approx(0.6)  # type: ignore[attr-defined]
        assert msg.pose.position.y == pytest.approx(2.0)  # type: ignore[attr-defined]


@pytest.mark.parametrize("fmt", ["mcap-ros2", "mcap-protobuf"])
def test_mcap_decodes_with_mcap_library(tmp_path: Path, fmt: str) -> None:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    path = tmp_path / "r.mcap"
    _write(path, fmt)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders(), ProtobufDecoders()])
        assert reader.get_header().profile == ("ros2" if fmt == "mcap-ros2" else "")
        decoded = {
            c.topic: (s.name if s else "", m.log_time, d)
            for s, c, m, d in reader.iter_decoded_messages()
        }
        names = {t: v[0] for t, v in decoded.items()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    if fmt == "mcap-ros2":
        assert names["/cam/image/compressed"] == "sensor_msgs/msg/CompressedImage"
        assert names["/cam/camera_info"] == "sensor_msgs/msg/CameraInfo"
        info = decoded["/cam/camera_info"][2]
        assert list(info.k) == pytest.approx(list(CAM.K.reshape(-1)))
    else:
        assert names["/cam/image/compressed"] == "foxglove.CompressedImage"
        assert names["/cam/camera_info"] == "foxglove.CameraCalibration"
        assert names["/gt/pose"] == "foxglove.PoseInFrame"
        assert names["/tf"] == "foxglove.FrameTransforms"
        info = decoded["/cam/camera_info"][2]
        assert list(info.D) == pytest.approx(list(CAM.distortion))
    assert names["/imu"] == "sensor_msgs/msg/Imu"  # cdr in both profiles
    assert decoded["/imu"][2].linear_acceleration.z == pytest.approx(9.81)
    assert decoded["/gt/pose"][1] == T0 + 200_000_000
    assert metadata["config"] == {"a": "b"}
    assert metadata["logproc"]["format"] == fmt


def test_exception_leaves_no_output(tmp_path: Path) -> None:
    target = tmp_path / "out.mcap"
    target.write_bytes(b"previous")
    with pytest.raises(RuntimeError), RecordingWriter(target, "mcap-ros2") as w:
        w.write_image("/cam", T0, T0, _image(), "camera")
        raise RuntimeError("boom")
    assert target.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]


def test_bad_image_is_a_writer_error(tmp_path: Path) -> None:
    with RecordingWriter(tmp_path / "o.mcap", "mcap-ros2") as w, pytest.raises(WriterError):
        w.write_image("/cam", T0, T0, np.zeros((4, 4, 2), np.uint8), "camera")


def test_unknown_format(tmp_path: Path) -> None:
    with pytest.raises(WriterError, match="unknown recording format"):
        RecordingWriter(tmp_path / "o.x", "zip")  # type: ignore[arg-type]


@pytest.mark.parametrize("encoding", sorted(RAW_ENCODINGS))
def test_raw_encodings_round_trip(encoding: str) -> None:
    rng = np.random.default_rng(1)
    # Flat 2x2 blocks so that demosaicing and 4:2:2 chroma are exact up to rounding.
    small = (rng.random((6, 8, 3)) * 255).astype(np.uint8)
    rgb = np.repeat(np.repeat(small, 2, axis=0), 2, axis=1)
    channels = RAW_ENCODINGS[encoding][0]
    expected = (
        rgb
        if channels >= 2 or encoding.startswith("bayer_")
        else np.asarray(
            np.clip(0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2] + 0.5, 0, 255),
            dtype=np.uint8,
        )
    )
    data, step = encode_raw(rgb, encoding)
    out = decode_raw(data, 12, 16, encoding, step)
    assert out.shape == expected.shape
    tol = 0 if channels in (3, 4) else (1 if channels == 1 else 3)
    if encoding.startswith("bayer_"):
        # Demosaicing interpolates across pixels: check the pattern with a flat colour.
        flat = np.empty_like(rgb)
        flat[...] = (200, 100, 30)
        data, step = encode_raw(flat, encoding)
        out = decode_raw(data, 12, 16, encoding, step)
        assert np.abs(out[2:-2, 2:-2].astype(int) - flat[2:-2, 2:-2].astype(int)).max() <= 1
    else:
        assert np.abs(out.astype(int) - expected.astype(int)).max() <= tol
