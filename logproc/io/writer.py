"""Write recordings: MCAP (ROS 2 cdr or Foxglove protobuf), ROS 1 .bag, ROS 2 .db3 bag folders.

Used by the simulator, ``logproc import-images`` and the tests to make fixtures in every
container. The output is written next to the target as ``PATH.tmp-…`` and renamed into place
on a clean :meth:`RecordingWriter.close`; when the ``with`` block raises, the temp output is
removed and the target is left as it was. The container side (temp output, the MCAP sink and
the rosbags writers, serialized messages, metadata) is :mod:`logproc.io.container_writer`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from types import TracebackType
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from logproc.errors import WriterError
from logproc.geometry import Camera, Pose, split_stamp
from logproc.io import _ros
from logproc.io.container_writer import ContainerWriter
from logproc.io.images import UnknownEncodingError, encode_compressed, encode_raw
from logproc.records import ImuSample, PoseSample

#: ROS camera_info distortion model names <-> Foxglove CameraCalibration names.
_FOXGLOVE_DISTORTION = {"equidistant": "kannala_brandt"}


def mcap_profile(message_encodings: Iterable[str]) -> str:
    """The MCAP header profile for channels of these message encodings.

    ``ros2`` when every channel is ``cdr`` (the MCAP spec's ros2 profile); ``""`` (no profile,
    as the spec asks for files that mix encodings) otherwise. rosbags reads only the former.
    """
    return "ros2" if set(message_encodings) <= {"cdr"} else ""


class RecordingWriter(ContainerWriter):
    """Write camera frames, intrinsics, IMU, poses and TF into one recording.

    ``fmt``: ``mcap-ros2`` (profile ros2, cdr, ros2msg schemas), ``mcap-protobuf`` (Foxglove
    schemas; IMU has no Foxglove schema and is written as ROS 2 cdr ``sensor_msgs/msg/Imu`` in
    the same file), ``bag1`` (ROS 1 .bag), ``bag2`` (ROS 2 bag folder, sqlite3 .db3).
    ``publish_time`` is ``log_time``; a bag's timestamp is the ``log_time``.
    ``profile_metadata`` goes into a metadata record ``logproc`` (with the logproc version).
    ``compression`` and ``chunk_size`` (bytes) set the MCAP chunking. ``profile`` overrides the
    MCAP header's profile (default: ``ros2`` for ``mcap-ros2``, ``""`` for ``mcap-protobuf``);
    under ``ros2`` only ``cdr`` channels may be written (the MCAP spec's ros2 profile, and what
    rosbags checks), see :func:`mcap_profile`.
    """

    # -- context manager ------------------------------------------------------------------

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # -- typed messages -------------------------------------------------------------------

    def write_camera_info(
        self, topic: str, stamp_ns: int, log_time_ns: int, camera: Camera, frame_id: str
    ) -> None:
        """Intrinsics: ``sensor_msgs/msg/CameraInfo`` or ``foxglove.CameraCalibration``.

        A camera without distortion is written as ``plumb_bob`` with D = 0 (what ROS drivers do).
        """
        model = camera.distortion_model
        dist = list(camera.distortion)
        if model == "none":
            model, dist = "plumb_bob", [0.0] * 5
        k = [float(v) for v in camera.K.reshape(-1)]
        r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        p = [camera.fx, 0.0, camera.cx, 0.0, 0.0, camera.fy, camera.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        if self.fmt == "mcap-protobuf":
            from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration

            msg = CameraCalibration(
                timestamp=_pb_time(stamp_ns),
                frame_id=frame_id,
                width=camera.width,
                height=camera.height,
                distortion_model=_FOXGLOVE_DISTORTION.get(model, model),
                D=dist,
                K=k,
                R=r,
                P=p,
            )
            self.write_protobuf(topic, msg, log_time_ns)
            return
        t = self.types
        arrays = {
            "d": np.asarray(dist, dtype=np.float64),
            "k": np.asarray(k, dtype=np.float64),
            "r": np.asarray(r, dtype=np.float64),
            "p": np.asarray(p, dtype=np.float64),
        }
        if self.ros_version == 1:
            arrays = {name.upper(): value for name, value in arrays.items()}
        msg = t["sensor_msgs/msg/CameraInfo"](
            header=self._header(stamp_ns, frame_id, topic),
            height=camera.height,
            width=camera.width,
            distortion_model=model,
            binning_x=0,
            binning_y=0,
            roi=t["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            ),
            **arrays,
        )
        self.write_ros(topic, "sensor_msgs/msg/CameraInfo", msg, log_time_ns)

    def write_image(
        self,
        topic: str,
        stamp_ns: int,
        log_time_ns: int,
        image: NDArray[np.uint8],
        frame_id: str,
        *,
        encoding: Literal["jpeg", "png", "raw"] = "jpeg",
        jpeg_quality: int = 90,
        raw_encoding: str | None = None,
    ) -> None:
        """A frame, uint8 (H, W) mono or (H, W, 3) RGB.

        ``jpeg``/``png``: ``sensor_msgs/msg/CompressedImage`` or ``foxglove.CompressedImage``;
        ``raw``: ``sensor_msgs/msg/Image`` or ``foxglove.RawImage`` in ``raw_encoding``
        (default ``mono8`` / ``rgb8``; also bgr8, rgba8, bgra8, mono16, bayer_*8, yuv422, ...).
        """
        img = np.asarray(image)
        try:
            if encoding == "raw":
                enc = raw_encoding or ("mono8" if img.ndim == 2 else "rgb8")
                data, step = encode_raw(img, enc)
            elif encoding in ("jpeg", "png"):
                data = encode_compressed(img, encoding, jpeg_quality=jpeg_quality)
            else:
                raise UnknownEncodingError(f"unknown image encoding {encoding!r}")
        except ValueError as err:
            raise WriterError(f"cannot encode image for {topic}: {err}", path=self.path) from err
        height, width = int(img.shape[0]), int(img.shape[1])
        if encoding != "raw":
            self.write_compressed_image(topic, stamp_ns, log_time_ns, data, encoding, frame_id)
            return
        if self.fmt == "mcap-protobuf":
            from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

            self.write_protobuf(
                topic,
                RawImage(
                    timestamp=_pb_time(stamp_ns),
                    frame_id=frame_id,
                    width=width,
                    height=height,
                    encoding=enc,
                    step=step,
                    data=data,
                ),
                log_time_ns,
            )
            return
        msg = self.types["sensor_msgs/msg/Image"](
            header=self._header(stamp_ns, frame_id, topic),
            height=height,
            width=width,
            encoding=enc,
            is_bigendian=0,
            step=step,
            data=np.frombuffer(data, dtype=np.uint8),
        )
        self.write_ros(topic, "sensor_msgs/msg/Image", msg, log_time_ns)

    def write_compressed_image(
        self, topic: str, stamp_ns: int, log_time_ns: int, data: bytes, fmt: str, frame_id: str
    ) -> None:
        """Already compressed bytes (``fmt`` = ``jpeg`` / ``png``) as a CompressedImage, unchanged."""
        if self.fmt == "mcap-protobuf":
            from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

            msg = CompressedImage(
                timestamp=_pb_time(stamp_ns), frame_id=frame_id, data=bytes(data), format=fmt
            )
            self.write_protobuf(topic, msg, log_time_ns)
            return
        ros = self.types["sensor_msgs/msg/CompressedImage"](
            header=self._header(stamp_ns, frame_id, topic),
            format=fmt,
            data=np.frombuffer(data, dtype=np.uint8),
        )
        self.write_ros(topic, "sensor_msgs/msg/CompressedImage", ros, log_time_ns)

    def write_imu(self, topic: str, sample: ImuSample) -> None:
        """``sensor_msgs/msg/Imu`` (ROS 2 cdr also in protobuf MCAPs: Foxglove has no IMU schema).

        Without an orientation, ``orientation_covariance[0] = -1`` (the ROS convention).
        """
        version = self.ros_version
        t = _ros.typestore(version).types
        cov_unknown = np.zeros(9, dtype=np.float64)
        orient_cov = np.zeros(9, dtype=np.float64)
        if sample.orientation_quat_xyzw is None:
            qx, qy, qz, qw = 0.0, 0.0, 0.0, 1.0
            orient_cov[0] = -1.0
        else:
            qx, qy, qz, qw = (float(v) for v in sample.orientation_quat_xyzw)
        gx, gy, gz = (float(v) for v in sample.angular_velocity_xyz)
        ax, ay, az = (float(v) for v in sample.linear_acceleration_xyz)
        msg = t["sensor_msgs/msg/Imu"](
            header=_ros.ros_header(
                version, sample.stamp_ns, sample.frame_id, self._sequence.get(topic, 0)
            ),
            orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
            orientation_covariance=orient_cov,
            angular_velocity=t["geometry_msgs/msg/Vector3"](x=gx, y=gy, z=gz),
            angular_velocity_covariance=cov_unknown,
            linear_acceleration=t["geometry_msgs/msg/Vector3"](x=ax, y=ay, z=az),
            linear_acceleration_covariance=cov_unknown.copy(),
        )
        self.write_ros(topic, "sensor_msgs/msg/Imu", msg, sample.log_time_ns)

    def write_pose(self, topic: str, sample: PoseSample) -> None:
        """``geometry_msgs/msg/PoseStamped`` or ``foxglove.PoseInFrame`` (frame = ``frame_id``)."""
        pose = sample.parent_from_child
        if self.fmt == "mcap-protobuf":
            from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

            msg = PoseInFrame(
                timestamp=_pb_time(sample.stamp_ns), frame_id=sample.frame_id, pose=_pb_pose(pose)
            )
            self.write_protobuf(topic, msg, sample.log_time_ns)
            return
        t = self.types
        msg = t["geometry_msgs/msg/PoseStamped"](
            header=self._header(sample.stamp_ns, sample.frame_id, topic),
            pose=_ros.ros_pose(self.ros_version, pose),
        )
        self.write_ros(topic, "geometry_msgs/msg/PoseStamped", msg, sample.log_time_ns)

    def write_tf(self, topic: str, samples: Sequence[PoseSample], *, static: bool = False) -> None:
        """One ``tf2_msgs/msg/TFMessage`` / ``foxglove.FrameTransforms`` holding ``samples``.

        Each sample is ``frame_id -> child_frame_id`` (parent_from_child). The message's
        log_time is the latest sample's. ``static`` marks a ROS 1 connection as latching;
        choose the topic (``/tf_static``) for it.
        """
        if not samples:
            return
        log_time = max(s.log_time_ns for s in samples)
        if self.fmt == "mcap-protobuf":
            from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
            from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

            transforms = [
                FrameTransform(
                    timestamp=_pb_time(s.stamp_ns),
                    parent_frame_id=s.frame_id,
                    child_frame_id=s.child_frame_id,
                    translation=_pb_vector(s.parent_from_child),
                    rotation=_pb_quat(s.parent_from_child),
                )
                for s in samples
            ]
            self.write_protobuf(topic, FrameTransforms(transforms=transforms), log_time)
            return
        t = self.types
        stamped = [
            t["geometry_msgs/msg/TransformStamped"](
                header=self._header(s.stamp_ns, s.frame_id, topic),
                child_frame_id=s.child_frame_id,
                transform=_ros.ros_transform(self.ros_version, s.parent_from_child),
            )
            for s in samples
        ]
        msg = t["tf2_msgs/msg/TFMessage"](transforms=stamped)
        self.write_ros(topic, "tf2_msgs/msg/TFMessage", msg, log_time, latching=static)


def _pb_time(stamp_ns: int) -> Any:
    from google.protobuf.timestamp_pb2 import Timestamp

    sec, nanosec = split_stamp(stamp_ns)
    return Timestamp(seconds=sec, nanos=nanosec)


def _pb_vector(pose: Pose) -> Any:
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

    x, y, z = (float(v) for v in pose.translation)
    return Vector3(x=x, y=y, z=z)


def _pb_quat(pose: Pose) -> Any:
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion

    qx, qy, qz, qw = (float(v) for v in pose.quat_xyzw)
    return Quaternion(x=qx, y=qy, z=qz, w=qw)


def _pb_pose(pose: Pose) -> Any:
    from foxglove_schemas_protobuf.Pose_pb2 import Pose as PbPose

    return PbPose(position=_pb_vector(pose), orientation=_pb_quat(pose))
