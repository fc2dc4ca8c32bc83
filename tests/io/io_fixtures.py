"""Helpers for the io tests: small recordings written with logproc's own writer (and, for the
ROS 1-in-MCAP and JSON encodings, with rosbags serialization / the plain mcap writer)."""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from logproc.geometry import Camera, Pose, exp_so3
from logproc.io import RecordingWriter
from logproc.records import ImuSample, PoseSample

T0 = 1_700_000_000_000_000_000
DT = 100_000_000  # 10 Hz frames
CAM = Camera(64, 48, 50.0, 51.0, 31.5, 23.5, "plumb_bob", (0.1, -0.01, 0.001, 0.002, 0.0))
NAMES = {"mcap-ros2": "rec.mcap", "mcap-protobuf": "rec.mcap", "bag1": "rec.bag", "bag2": "rec"}


def image(i: int) -> NDArray[np.uint8]:
    """A smooth, frame-dependent RGB image (64x48) that JPEG keeps well."""
    y, x = np.mgrid[0:48, 0:64].astype(np.float64)
    r = 128 + 100 * np.sin(x / 9.0 + i)
    g = 128 + 100 * np.cos(y / 7.0 - i)
    b = 128 + 60 * np.sin((x + y) / 11.0)
    return np.asarray(np.clip(np.stack([r, g, b], axis=2), 0, 255), dtype=np.uint8)


def pose(i: int) -> Pose:
    return Pose(exp_so3(np.array([0.0, 0.05 * i, 0.01])), np.array([0.1 * i, 0.0, 1.0]))


@dataclass
class Spec:
    path: Path
    fmt: str
    n: int


def write_recording(
    path: Path,
    fmt: str,
    *,
    n: int = 6,
    encoding: str = "png",
    raw_encoding: str | None = None,
    imu: bool = True,
    poses: bool = True,
    tf: bool = False,
    camera_info: bool = True,
    stamps: list[int] | None = None,
) -> Spec:
    """Frames + camera info (+ IMU at 4x the frame rate, + GT poses, + TF odom->base->camera)."""
    stamps = stamps or [T0 + i * DT for i in range(n)]
    with RecordingWriter(path, fmt) as w:  # type: ignore[arg-type]
        if tf:
            w.write_tf(
                "/tf_static",
                [PoseSample(T0, T0, "base", "camera", Pose(np.eye(3), np.array([0.0, 0.0, 0.5])))],
                static=True,
            )
        for i, t in enumerate(stamps):
            if camera_info:
                w.write_camera_info("/cam/camera_info", t, t, CAM, "camera")
            w.write_image(
                "/cam/image",
                t,
                t,
                image(i),
                "camera",
                encoding=encoding,  # type: ignore[arg-type]
                raw_encoding=raw_encoding,
            )
            if imu:
                for k in range(4):
                    ti = t + k * DT // 4
                    w.write_imu(
                        "/imu",
                        ImuSample(
                            ti,
                            ti,
                            "imu",
                            np.array([0.01 * k, 0.0, 0.0]),
                            np.array([0.0, 0.0, 9.81]),
                        ),
                    )
            if poses:
                w.write_pose("/gt/pose", PoseSample(t, t, "map", "", pose(i)))
            if tf:
                w.write_tf("/tf", [PoseSample(t, t, "odom", "base", pose(i))])
    return Spec(path, fmt, len(stamps))


def write_ros1_mcap(path: Path, n: int = 4) -> None:
    """An MCAP with ROS 1 message encoding (schema ros1msg), as ``mcap convert`` makes from bags."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    types = store.types
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros1", library="test")
        ids = {}
        for topic, msgtype in (
            ("/cam/image/compressed", "sensor_msgs/msg/CompressedImage"),
            ("/cam/camera_info", "sensor_msgs/msg/CameraInfo"),
        ):
            msgdef, _md5 = store.generate_msgdef(msgtype)
            sid = w.register_schema(msgtype.replace("/msg/", "/"), "ros1msg", msgdef.encode())
            ids[topic] = w.register_channel(topic, "ros1", sid)
        import cv2

        for i in range(n):
            t = T0 + i * DT
            stamp = types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
            header = types["std_msgs/msg/Header"](seq=i, stamp=stamp, frame_id="camera")
            _ok, jpg = cv2.imencode(".png", image(i)[:, :, ::-1])
            img = types["sensor_msgs/msg/CompressedImage"](
                header=header, format="png", data=jpg.reshape(-1)
            )
            info = types["sensor_msgs/msg/CameraInfo"](
                header=header,
                height=CAM.height,
                width=CAM.width,
                distortion_model="plumb_bob",
                D=np.array(CAM.distortion),
                K=CAM.K.reshape(-1),
                R=np.eye(3).reshape(-1),
                P=np.zeros(12),
                binning_x=0,
                binning_y=0,
                roi=types["sensor_msgs/msg/RegionOfInterest"](
                    x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
                ),
            )
            w.add_message(
                ids["/cam/camera_info"],
                t,
                bytes(store.serialize_ros1(info, "sensor_msgs/msg/CameraInfo")),
                t,
            )
            w.add_message(
                ids["/cam/image/compressed"],
                t,
                bytes(store.serialize_ros1(img, "sensor_msgs/msg/CompressedImage")),
                t,
            )
        w.finish()  # type: ignore[no-untyped-call]


def write_json_mcap(path: Path, n: int = 4) -> None:
    """A JSON-encoded MCAP with Foxglove schemas (bytes base64), via the plain mcap writer."""
    import cv2
    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        img_sid = w.register_schema("foxglove.CompressedImage", "jsonschema", b"{}")
        cal_sid = w.register_schema("foxglove.CameraCalibration", "jsonschema", b"{}")
        pose_sid = w.register_schema("foxglove.PoseInFrame", "jsonschema", b"{}")
        img_ch = w.register_channel("/cam/image", "json", img_sid)
        cal_ch = w.register_channel("/cam/calibration", "json", cal_sid)
        pose_ch = w.register_channel("/gt/pose", "json", pose_sid)
        for i in range(n):
            t = T0 + i * DT
            ts = {"sec": t // 10**9, "nsec": t % 10**9}
            _ok, png = cv2.imencode(".png", image(i)[:, :, ::-1])
            img = {
                "timestamp": ts,
                "frame_id": "camera",
                "format": "png",
                "data": base64.b64encode(png.tobytes()).decode(),
            }
            cal = {
                "timestamp": ts,
                "frame_id": "camera",
                "width": CAM.width,
                "height": CAM.height,
                "distortion_model": "plumb_bob",
                "D": list(CAM.distortion),
                "K": CAM.K.reshape(-1).tolist(),
                "R": np.eye(3).reshape(-1).tolist(),
                "P": [0.0] * 12,
            }
            p = pose(i)
            x, y, z = p.translation.tolist()
            qx, qy, qz, qw = p.quat_xyzw.tolist()
            pm = {
                "timestamp": ts,
                "frame_id": "map",
                "pose": {
                    "position": {"x": x, "y": y, "z": z},
                    "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
                },
            }
            w.add_message(cal_ch, t, json.dumps(cal).encode(), t)
            w.add_message(img_ch, t, json.dumps(img).encode(), t)
            w.add_message(pose_ch, t, json.dumps(pm).encode(), t)
        w.finish()  # type: ignore[no-untyped-call]


def write_bag2_mcap_storage(path: Path, n: int = 4) -> None:
    """A ROS 2 bag folder with MCAP storage (rosbags writer)."""
    import cv2
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = store.types
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(
            "/cam/image/compressed", "sensor_msgs/msg/CompressedImage", typestore=store
        )
        for i in range(n):
            t = T0 + i * DT
            header = types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                frame_id="camera",
            )
            _ok, png = cv2.imencode(".png", image(i)[:, :, ::-1])
            msg = types["sensor_msgs/msg/CompressedImage"](
                header=header, format="png", data=png.reshape(-1)
            )
            w.write(conn, t, bytes(store.serialize_cdr(msg, "sensor_msgs/msg/CompressedImage")))
