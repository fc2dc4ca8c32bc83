"""Write recordings: MCAP (ROS 2 cdr or Foxglove protobuf), ROS 1 .bag, ROS 2 .db3 bag folders.

Used by the simulator, ``logproc import-images`` and the tests to make fixtures in every
container. The output is written next to the target as ``PATH.tmp-…`` and renamed into place
on a clean :meth:`RecordingWriter.close`; when the ``with`` block raises, the temp output is
removed and the target is left as it was.
"""

from __future__ import annotations

import os
import secrets
import shutil
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from logproc import __version__, files
from logproc.errors import WriterError
from logproc.geometry import Camera, Pose, split_stamp
from logproc.io import _ros
from logproc.io.images import UnknownEncodingError, encode_compressed, encode_raw
from logproc.records import ImuSample, PoseSample

RecordingFormat = Literal["mcap-ros2", "mcap-protobuf", "bag1", "bag2"]
RECORDING_FORMATS: tuple[str, ...] = get_args(RecordingFormat)
Compression = Literal["zstd", "lz4", "none"]

#: ROS camera_info distortion model names <-> Foxglove CameraCalibration names.
_FOXGLOVE_DISTORTION = {"equidistant": "kannala_brandt"}


def mcap_profile(message_encodings: Iterable[str]) -> str:
    """The MCAP header profile for channels of these message encodings.

    ``ros2`` when every channel is ``cdr`` (the MCAP spec's ros2 profile); ``""`` (no profile,
    as the spec asks for files that mix encodings) otherwise. rosbags reads only the former.
    """
    return "ros2" if set(message_encodings) <= {"cdr"} else ""


def temp_sibling(path: Path) -> Path:
    """A fresh temp name next to ``path`` (same file system, so the final rename is atomic)."""
    return path.with_name(f"{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")


def replace_path(src: Path, dst: Path) -> None:
    """Move ``src`` (file or folder) onto ``dst``, replacing what is there."""
    if dst.is_dir() and not dst.is_symlink():
        old = temp_sibling(dst)
        os.replace(dst, old)
        os.replace(src, dst)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(src, dst)


def _replaceable(path: Path, fmt: str) -> Path:
    """Where the finished output goes (a symlink's target); refuses what must not be replaced:
    devices, pipes, a folder (unless it is an empty folder or a ROS 2 bag, for ``bag2``)."""
    target = files.output_target(path)
    if not target.exists() or target.is_file():
        return target
    if target.is_dir():
        if fmt == "bag2" and (not any(target.iterdir()) or (target / "metadata.yaml").is_file()):
            return target
        raise WriterError("the output is a folder", path=path, hint="give a file path that is not a folder")
    raise WriterError(
        "the output is not a regular file (a device or a pipe cannot hold a recording)", path=path
    )


class _McapSink:
    """The mcap writer with schema/channel bookkeeping; any message encoding."""

    def __init__(self, path: Path, profile: str, compression: Compression, chunk_size: int) -> None:
        from mcap.writer import CompressionType, Writer

        self._file = path.open("wb")
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[compression]
        self.writer = Writer(self._file, compression=comp, chunk_size=chunk_size)
        self.writer.start(profile=profile, library=f"logproc {__version__}")
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[tuple[str, int, str], int] = {}

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding, data)
        if key not in self._schemas:
            self._schemas[key] = self.writer.register_schema(name, encoding, data)
        return self._schemas[key]

    def channel(
        self,
        topic: str,
        schema_id: int,
        message_encoding: str,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        key = (topic, schema_id, message_encoding)
        if key not in self._channels:
            self._channels[key] = self.writer.register_channel(
                topic, message_encoding, schema_id, dict(metadata or {})
            )
        return self._channels[key]

    def message(
        self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int, sequence: int
    ) -> None:
        self.writer.add_message(channel_id, log_time_ns, data, publish_time_ns, sequence=sequence)

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        self.writer.add_metadata(name, dict(data))

    def finish(self) -> None:
        self.writer.finish()  # type: ignore[no-untyped-call]
        self._file.close()

    def abort(self) -> None:
        self._file.close()


class RecordingWriter:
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

    def __init__(
        self,
        path: str | Path,
        fmt: RecordingFormat,
        *,
        profile_metadata: dict[str, str] | None = None,
        compression: Compression = "zstd",
        chunk_size: int = 1 << 20,
        overwrite: bool = True,
        profile: str | None = None,
    ) -> None:
        if fmt not in RECORDING_FORMATS:
            raise WriterError(
                f"unknown recording format {fmt!r}",
                path=path,
                hint=f"use one of {', '.join(RECORDING_FORMATS)}",
            )
        self.path = Path(path)
        self.fmt: RecordingFormat = fmt
        if self.path.exists() and not overwrite:
            raise WriterError("output exists already", path=self.path, hint="pass overwrite=True")
        self._target = _replaceable(self.path, fmt)
        if not self.path.parent.is_dir():
            raise WriterError(
                "output folder does not exist", path=self.path, hint="create the folder first"
            )
        self.ros_version = 1 if fmt == "bag1" else 2
        #: the MCAP header's profile ("" for bags)
        self.profile = ""
        self._closed = False
        self._sequence: dict[str, int] = {}
        self._rosbag: Any = None
        self._connections: dict[tuple[str, str], Any] = {}
        self._bag_metadata: dict[str, dict[str, str]] = {}
        self._custom_types: dict[str, str] = {}
        self._msgdefs: dict[str, bytes] = {}
        self._store = _ros.typestore(self.ros_version)
        self._mcap: _McapSink | None = None
        try:
            if fmt in ("mcap-ros2", "mcap-protobuf"):
                self._tmp = temp_sibling(self._target)
                if profile is None:
                    profile = "ros2" if fmt == "mcap-ros2" else ""
                self.profile = profile
                self._mcap = _McapSink(self._tmp, profile, compression, chunk_size)
            elif fmt == "bag1":
                from rosbags.rosbag1 import Writer as Bag1Writer

                self._tmp = temp_sibling(self._target)
                self._rosbag = Bag1Writer(self._tmp)
                if compression == "lz4":
                    self._rosbag.set_compression(Bag1Writer.CompressionFormat.LZ4)
                self._rosbag.open()
            else:
                from rosbags.rosbag2 import Writer as Bag2Writer

                # The .db3 inside is named after its folder: build it under its final name in a
                # temp parent, then move the folder.
                self._tmp = temp_sibling(self._target)
                self._tmp.mkdir()
                self._rosbag = Bag2Writer(self._tmp / self._target.name, version=8)
                self._rosbag.open()
        except OSError as err:
            raise WriterError(f"cannot create output: {err}", path=self.path) from err
        meta = {"logproc_version": __version__, "format": fmt, **(profile_metadata or {})}
        self.write_metadata("logproc", meta)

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

    def close(self) -> None:
        """Finish the container and rename it into place."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._mcap is not None:
                self._mcap.finish()
                replace_path(self._tmp, self._target)
            elif self.fmt == "bag1":
                self._rosbag.close()
                replace_path(self._tmp, self._target)
            else:
                for name, data in self._bag_metadata.items():
                    for key, value in data.items():
                        self._rosbag.set_custom_data(f"{name}.{key}", value)
                self._rosbag.close()
                replace_path(self._tmp / self._target.name, self._target)
                shutil.rmtree(self._tmp, ignore_errors=True)
        except Exception as err:
            self._remove_tmp()
            raise WriterError(f"cannot finish output: {err}", path=self.path) from err

    def abort(self) -> None:
        """Drop the temp output; the target path is untouched."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._mcap is not None:
                self._mcap.abort()
            elif self._rosbag is not None:
                self._rosbag.abort()
        finally:
            self._remove_tmp()

    def _remove_tmp(self) -> None:
        if self._tmp.is_dir():
            shutil.rmtree(self._tmp, ignore_errors=True)
        else:
            self._tmp.unlink(missing_ok=True)

    # -- low level ------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise WriterError("writer is closed", path=self.path)

    def register_msgdef(self, msgtype: str, msgdef: str) -> None:
        """Register a custom ROS message type (``pkg/msg/Name``) from its ``.msg`` text."""
        from rosbags.typesys import get_types_from_msg

        if self.ros_version == 2 and self._store is _ros.typestore(2):
            self._store = _ros.fresh_typestore(2)
        elif self.ros_version == 1 and self._store is _ros.typestore(1):
            self._store = _ros.fresh_typestore(1)
        self._store.register(get_types_from_msg(msgdef, msgtype))
        self._custom_types[msgtype] = msgdef
        self._msgdefs.pop(msgtype, None)

    @property
    def types(self) -> Any:
        """The typestore's message classes, keyed ``pkg/msg/Name``."""
        return self._store.types

    def write_ros(
        self,
        topic: str,
        msgtype: str,
        message: object,
        log_time_ns: int,
        *,
        publish_time_ns: int | None = None,
        latching: bool = False,
    ) -> None:
        """Serialize a typestore message (ROS 1 or ROS 2 per format) and write it."""
        self._check_open()
        store = self._store
        if self.ros_version == 1:
            data = bytes(store.serialize_ros1(message, msgtype))
        else:
            data = bytes(store.serialize_cdr(message, msgtype))
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        if self._mcap is not None:
            msgdef = self._msgdefs.get(msgtype)
            if msgdef is None:
                msgdef = store.generate_msgdef(msgtype, ros_version=2)[0].encode()
                self._msgdefs[msgtype] = msgdef
            schema_id = self._mcap.schema(msgtype, "ros2msg", msgdef)
            channel_id = self._mcap.channel(topic, schema_id, "cdr")
            self._mcap.message(channel_id, data, log_time_ns, publish, self._next_sequence(topic))
            return
        key = (topic, msgtype)
        conn = self._connections.get(key)
        if conn is None:
            if self.ros_version == 1:
                conn = self._rosbag.add_connection(
                    topic, msgtype, typestore=store, latching=1 if latching else None
                )
            else:
                conn = self._rosbag.add_connection(topic, msgtype, typestore=store)
            self._connections[key] = conn
        self._rosbag.write(conn, log_time_ns, data)

    def write_protobuf(
        self, topic: str, message: Any, log_time_ns: int, *, publish_time_ns: int | None = None
    ) -> None:
        """Write a protobuf message (e.g. a Foxglove schema) into an MCAP."""
        self._check_open()
        if self._mcap is None:
            raise WriterError(
                f"protobuf messages need an MCAP output, not {self.fmt}", path=self.path
            )
        self._check_encoding(topic, "protobuf")
        from mcap_protobuf.schema import build_file_descriptor_set

        cls = type(message)
        name = cls.DESCRIPTOR.full_name
        fds = self._msgdefs.get(name)
        if fds is None:
            fds = build_file_descriptor_set(cls).SerializeToString()
            self._msgdefs[name] = fds
        schema_id = self._mcap.schema(name, "protobuf", fds)
        channel_id = self._mcap.channel(topic, schema_id, "protobuf")
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        self._mcap.message(
            channel_id,
            message.SerializeToString(),
            log_time_ns,
            publish,
            self._next_sequence(topic),
        )

    def write_raw(
        self,
        topic: str,
        *,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int,
        sequence: int = 0,
        channel_metadata: Mapping[str, str] | None = None,
    ) -> None:
        """Copy an already serialized message through unchanged (MCAP outputs only)."""
        self._check_open()
        if self._mcap is None:
            raise WriterError(f"copy-through needs an MCAP output, not {self.fmt}", path=self.path)
        self._check_encoding(topic, message_encoding)
        schema_id = (
            self._mcap.schema(schema_name, schema_encoding, schema_data) if schema_name else 0
        )
        channel_id = self._mcap.channel(topic, schema_id, message_encoding, channel_metadata)
        self._mcap.message(channel_id, data, log_time_ns, publish_time_ns, sequence)

    def _check_encoding(self, topic: str, message_encoding: str) -> None:
        if self.profile == "ros2" and message_encoding != "cdr":
            raise WriterError(
                f"{topic}: a {message_encoding!r} channel cannot go into a ros2-profile MCAP",
                path=self.path,
                hint="open the writer with profile=mcap_profile(<the channels' encodings>)",
            )

    def _next_sequence(self, topic: str) -> int:
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        return seq

    def _header(self, stamp_ns: int, frame_id: str, topic: str) -> Any:
        return _ros.ros_header(self.ros_version, stamp_ns, frame_id, self._sequence.get(topic, 0))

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

    def write_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (MCAP); ROS 2 bags keep it as ``custom_data`` ``name.key``.

        ROS 1 bags have no metadata record: it is dropped there (with a warning).
        """
        self._check_open()
        clean = {str(k): str(v) for k, v in data.items()}
        if self._mcap is not None:
            self._mcap.metadata(name, clean)
        elif self.fmt == "bag2":
            self._bag_metadata.setdefault(name, {}).update(clean)
        elif name != "logproc":
            warnings.warn(
                f"{self.path}: ROS 1 bags have no metadata records; {name!r} not written",
                stacklevel=2,
            )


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
