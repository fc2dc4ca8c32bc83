"""Messages -> records: decoders per message encoding, extractors per message type.

Decoders (``bytes -> object`` with attribute access) exist for ``cdr`` and ``ros1`` (rosbags,
types registered from the channel's schema), ``protobuf`` (the schema's FileDescriptorSet) and
``json`` (dicts wrapped for attribute access; ``bytes`` fields base64 as Foxglove writes them).
The extractors read ROS and Foxglove field layouts alike. ``sensor_msgs/msg/CompressedImage``
in cdr/ros1 skips the generic decoder: its payload is sliced out of the buffer directly.
"""

from __future__ import annotations

import base64
import functools
import json
import struct
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from logproc.errors import GeometryError, RecordingError
from logproc.geometry import Camera, Pose
from logproc.io._ros import pose_from_ros, stamp_ns_of
from logproc.io.base import ChannelInfo
from logproc.io.images import (
    MAX_IMAGE_PIXELS,
    Image,
    ImageDecodeError,
    ImageTooLargeError,
    UnknownEncodingError,
    decode_compressed,
    decode_raw,
)
from logproc.records import ImuSample, PoseSample

Decoder = Callable[[bytes], Any]

#: Normalized message types logproc reads, by role.
IMAGE_TYPES = {
    "sensor_msgs/msg/Image": "raw",
    "sensor_msgs/msg/CompressedImage": "compressed",
    "foxglove.RawImage": "raw",
    "foxglove.CompressedImage": "compressed",
}
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo", "foxglove.CameraCalibration")
IMU_TYPES = ("sensor_msgs/msg/Imu",)
POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
    "foxglove.PoseInFrame",
    "foxglove.PosesInFrame",
)
TF_TYPES = ("tf2_msgs/msg/TFMessage", "foxglove.FrameTransform", "foxglove.FrameTransforms")

#: Foxglove CameraCalibration distortion names -> ROS camera_info names.
_DISTORTION_ALIASES = {
    "kannala_brandt": "equidistant",
    "fisheye": "equidistant",
    "radtan": "plumb_bob",
    "": "plumb_bob",
}


class CorruptMessageError(ValueError):
    """A message cannot be decoded (skipped and counted, not fatal)."""


# -- decoders -------------------------------------------------------------------------------


class _Obj:
    """Attribute access over a JSON object."""

    __slots__ = ("_d",)

    def __init__(self, d: dict[str, Any]) -> None:
        self._d = d

    def __getattr__(self, name: str) -> Any:
        try:
            return _wrap(self._d[name])
        except KeyError:
            raise AttributeError(name) from None


def _wrap(value: Any) -> Any:
    if isinstance(value, dict):
        return _Obj(value)
    if isinstance(value, list):
        return [_wrap(v) for v in value]
    return value


def _ros_store(ros_version: int, channel: ChannelInfo) -> Any:
    return _ros_store_for(channel.msgtype, channel.schema_encoding, channel.schema_data)


@functools.lru_cache(maxsize=256)
def _ros_store_for(msgtype: str, schema_encoding: str, schema_data: bytes) -> Any:
    """A typestore with the schema's types (cached: parsing a schema costs tens of ms)."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    text = schema_data.decode("utf-8", "replace")
    if schema_encoding == "ros2idl":
        sep = "=" * 80 + "\n"
        parts = text.split(sep)[1:] if text.startswith(sep) else [text]
        for part in parts:
            idl = part.split("\n", 1)[1] if part.startswith("IDL: ") else part
            store.register(get_types_from_idl(idl))
    else:
        store.register(get_types_from_msg(text, msgtype))
    return store


def make_decoder(channel: ChannelInfo, path: Path) -> Decoder:
    """A ``bytes -> object`` decoder for an MCAP channel; RecordingError if there is none."""
    enc = channel.message_encoding
    try:
        if enc in ("cdr", "ros1"):
            if not channel.schema_data:
                raise RecordingError(
                    f"channel {channel.topic} ({enc}) has no schema to decode it", path=path
                )
            store = _ros_store(1 if enc == "ros1" else 2, channel)
            typename = channel.msgtype
            if enc == "ros1":
                return lambda data: store.deserialize_ros1(data, typename)
            return lambda data: store.deserialize_cdr(data, typename)
        if enc == "protobuf":
            from mcap.records import Schema
            from mcap_protobuf.decoder import DecoderFactory

            schema = Schema(
                id=1,
                name=channel.schema_name,
                encoding=channel.schema_encoding,
                data=channel.schema_data,
            )
            decoder = DecoderFactory().decoder_for("protobuf", schema)
            if decoder is None:
                raise RecordingError(
                    f"channel {channel.topic}: protobuf message without a protobuf schema",
                    path=path,
                )
            return decoder
        if enc == "json":
            return lambda data: _wrap(json.loads(bytes(data)))
    except RecordingError:
        raise
    except Exception as err:
        raise RecordingError(
            f"channel {channel.topic}: cannot build a decoder for {channel.schema_name!r}: {err}",
            path=path,
        ) from err
    raise RecordingError(
        f"channel {channel.topic}: unsupported message encoding {enc!r}",
        path=path,
        hint="supported: cdr, ros1, protobuf, json",
    )


# -- field access shared by ROS and Foxglove layouts ---------------------------------------


def _stamp_and_frame(msg: Any) -> tuple[int, str]:
    header = getattr(msg, "header", None)
    if header is not None:
        return stamp_ns_of(header.stamp), str(header.frame_id)
    ts = getattr(msg, "timestamp", None)
    return (stamp_ns_of(ts) if ts is not None else 0), str(getattr(msg, "frame_id", ""))


def _bytes_of(value: Any) -> bytes | np.ndarray:
    if isinstance(value, str):  # JSON: base64
        return base64.b64decode(value)
    if isinstance(value, np.ndarray):
        return value
    if isinstance(value, list):
        return np.asarray(value, dtype=np.uint8)
    return bytes(value)


def _first(msg: Any, *names: str) -> Any:
    for name in names:
        if hasattr(msg, name):
            return getattr(msg, name)
    raise AttributeError(names[0])


# -- images ---------------------------------------------------------------------------------


def _cdr_compressed_image(data: bytes) -> tuple[int, str, str, memoryview]:
    """Slice (stamp, frame_id, format, payload) out of a cdr CompressedImage without copying."""
    buf = memoryview(data)
    end = "<" if buf[1] & 1 else ">"
    sec, nanosec, n = struct.unpack_from(end + "iII", buf, 4)
    off = 16
    frame_id = bytes(buf[off : off + max(0, n - 1)]).decode("utf-8", "replace")
    off += n
    off += (-(off - 4)) % 4  # CDR aligns to the data start after the 4-byte encapsulation
    (n,) = struct.unpack_from(end + "I", buf, off)
    off += 4
    fmt = bytes(buf[off : off + max(0, n - 1)]).decode("utf-8", "replace")
    off += n
    off += (-(off - 4)) % 4
    (n,) = struct.unpack_from(end + "I", buf, off)
    off += 4
    if off + n > len(buf):
        raise ImageDecodeError(
            f"CompressedImage payload cut: {n} bytes declared, {len(buf) - off} left"
        )
    return sec * 1_000_000_000 + nanosec, frame_id, fmt, buf[off : off + n]


def _ros1_compressed_image(data: bytes) -> tuple[int, str, str, memoryview]:
    buf = memoryview(data)
    _seq, sec, nsec, n = struct.unpack_from("<IIII", buf, 0)
    off = 16
    frame_id = bytes(buf[off : off + n]).decode("utf-8", "replace")
    off += n
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    fmt = bytes(buf[off : off + n]).decode("utf-8", "replace")
    off += n
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    if off + n > len(buf):
        raise ImageDecodeError(
            f"CompressedImage payload cut: {n} bytes declared, {len(buf) - off} left"
        )
    return sec * 1_000_000_000 + nsec, frame_id, fmt, buf[off : off + n]


def image_fast_path(
    channel: ChannelInfo,
) -> Callable[[bytes], tuple[int, str, str, memoryview]] | None:
    """The direct slicer for cdr/ros1 CompressedImage, else None."""
    if channel.msgtype != "sensor_msgs/msg/CompressedImage":
        return None
    if channel.message_encoding == "cdr":
        return _cdr_compressed_image
    if channel.message_encoding == "ros1":
        return _ros1_compressed_image
    return None


def split_image(
    channel: ChannelInfo,
    data: bytes,
    decoder: Decoder,
    *,
    max_pixels: int | None = MAX_IMAGE_PIXELS,
) -> tuple[int, str, Callable[[], Image]]:
    """(stamp_ns, frame_id, pixels) of an image message; ``pixels()`` decodes the image.

    Splitting lets a reader decide on decimation from the stamp before paying for decoding.
    Raises CorruptMessageError when the message cannot be parsed; ``pixels()`` raises
    ImageDecodeError for a corrupt payload, UnknownEncodingError for an unknown encoding and
    ImageTooLargeError for an image over ``max_pixels``.
    """
    fast = image_fast_path(channel)
    if fast is not None:
        try:
            stamp, frame_id, fmt, payload = fast(data)
        except (struct.error, UnicodeDecodeError, IndexError, ImageDecodeError) as err:
            raise CorruptMessageError(f"cannot parse CompressedImage: {err}") from err
        return stamp, frame_id, lambda: decode_compressed(payload, fmt, max_pixels=max_pixels)
    try:
        msg = decoder(data)
        stamp, frame_id = _stamp_and_frame(msg)
    except Exception as err:
        raise CorruptMessageError(f"cannot decode {channel.msgtype}: {err}") from err
    compressed = IMAGE_TYPES.get(channel.msgtype) == "compressed"

    def pixels() -> Image:
        try:
            if compressed:
                return decode_compressed(
                    _bytes_of(msg.data), str(msg.format), max_pixels=max_pixels
                )
            return decode_raw(
                _bytes_of(msg.data),
                int(msg.height),
                int(msg.width),
                str(msg.encoding),
                int(msg.step),
                is_bigendian=bool(getattr(msg, "is_bigendian", False)),
                max_pixels=max_pixels,
            )
        except (ImageDecodeError, UnknownEncodingError, ImageTooLargeError):
            raise
        except (AttributeError, TypeError, ValueError, OverflowError) as err:  # damaged fields
            raise ImageDecodeError(f"{channel.msgtype} with unusable fields: {err}") from err

    return stamp, frame_id, pixels


def decode_image(channel: ChannelInfo, data: bytes, decoder: Decoder) -> tuple[int, str, Image]:
    """(stamp_ns, frame_id, uint8 (H, W) or (H, W, 3) RGB) of an image message."""
    stamp, frame_id, pixels = split_image(channel, data, decoder)
    return stamp, frame_id, pixels()


def image_encoding(channel: ChannelInfo, data: bytes, decoder: Decoder) -> str:
    """The image encoding / format of one message (for ``logproc info``)."""
    fast = image_fast_path(channel)
    if fast is not None:
        try:
            return fast(data)[2] or "?"
        except (struct.error, ImageDecodeError):
            return "?"
    try:
        msg = decoder(data)
    except Exception:
        return "?"
    if IMAGE_TYPES.get(channel.msgtype) == "compressed":
        return str(msg.format) or "?"
    return str(msg.encoding)


# -- intrinsics ----------------------------------------------------------------------------


def camera_from_fields(
    width: int, height: int, k: Iterable[float], model: str, d: Iterable[float]
) -> Camera | None:
    """A Camera from camera_info fields; None when K is all zero (an uncalibrated camera)."""
    kk = [float(v) for v in k]
    if len(kk) != 9 or kk[0] == 0.0 or kk[4] == 0.0:
        return None
    dist = tuple(float(v) for v in d)
    name = _DISTORTION_ALIASES.get(model.strip().lower(), model.strip().lower())
    if not any(abs(v) > 0 for v in dist):
        name, dist = "none", ()
    if name == "equidistant":
        dist = dist[:4]
    return Camera(
        width=int(width),
        height=int(height),
        fx=kk[0],
        fy=kk[4],
        cx=kk[2],
        cy=kk[5],
        distortion_model=name,
        distortion=dist,
    )


class CameraCache:
    """Camera-info messages repeat: decode each distinct payload once.

    The key is the message without its stamp (cdr: after the 4-byte encapsulation and the
    8-byte stamp; ros1: after seq + stamp), so one camera per frame costs a dict lookup.
    """

    def __init__(self, size: int = 16) -> None:
        self.size = size
        self._cache: dict[tuple[int, bytes], Camera | None] = {}

    def decode(self, channel: ChannelInfo, data: bytes, decoder: Decoder) -> Camera | None:
        if channel.message_encoding not in ("cdr", "ros1") or len(data) < 12:
            return decode_camera(channel, data, decoder)
        key = (channel.id, data[12:])
        if key in self._cache:
            return self._cache[key]
        cam = decode_camera(channel, data, decoder)
        if len(self._cache) >= self.size:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = cam
        return cam


def decode_camera(channel: ChannelInfo, data: bytes, decoder: Decoder) -> Camera | None:
    """A Camera from ``sensor_msgs/CameraInfo`` or ``foxglove.CameraCalibration``."""
    try:
        msg = decoder(data)
    except Exception as err:
        raise CorruptMessageError(f"cannot decode {channel.msgtype}: {err}") from err
    try:
        k = _first(msg, "k", "K")
        d = _first(msg, "d", "D")
        return camera_from_fields(int(msg.width), int(msg.height), k, str(msg.distortion_model), d)
    except (AttributeError, TypeError, ValueError, OverflowError) as err:  # damaged fields
        raise CorruptMessageError(f"{channel.msgtype} with unusable fields: {err}") from err


# -- IMU -----------------------------------------------------------------------------------


def decode_imu(channel: ChannelInfo, data: bytes, decoder: Decoder, log_time_ns: int) -> ImuSample:
    try:
        msg = decoder(data)
    except Exception as err:
        raise CorruptMessageError(f"cannot decode {channel.msgtype}: {err}") from err
    try:
        stamp, frame_id = _stamp_and_frame(msg)
        gyro = msg.angular_velocity
        acc = msg.linear_acceleration
        cov = np.asarray(list(msg.orientation_covariance), dtype=np.float64)
        q = msg.orientation
        quat = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
        unknown = (cov.size and cov[0] == -1.0) or not np.linalg.norm(quat) > 0
        return ImuSample(
            stamp_ns=stamp,
            log_time_ns=log_time_ns,
            frame_id=frame_id,
            angular_velocity_xyz=np.array([gyro.x, gyro.y, gyro.z], dtype=np.float64),
            linear_acceleration_xyz=np.array([acc.x, acc.y, acc.z], dtype=np.float64),
            orientation_quat_xyzw=None if unknown else quat,
        )
    except (AttributeError, TypeError, ValueError, OverflowError) as err:  # damaged fields
        raise CorruptMessageError(f"{channel.msgtype} with unusable fields: {err}") from err


# -- poses and transforms ------------------------------------------------------------------


def decode_poses(
    channel: ChannelInfo, data: bytes, decoder: Decoder, log_time_ns: int
) -> list[PoseSample]:
    """Pose samples of a pose-type or TF-type message (TF: one per transform).

    ``foxglove.PosesInFrame`` gives its last pose (the newest of a path).
    """
    try:
        msg = decoder(data)
    except Exception as err:
        raise CorruptMessageError(f"cannot decode {channel.msgtype}: {err}") from err
    t = channel.msgtype
    try:
        if t == "tf2_msgs/msg/TFMessage":
            return [
                PoseSample(
                    stamp_ns_of(tr.header.stamp),
                    log_time_ns,
                    str(tr.header.frame_id),
                    str(tr.child_frame_id),
                    pose_from_ros(tr.transform.translation, tr.transform.rotation),
                )
                for tr in msg.transforms
            ]
        if t in ("foxglove.FrameTransform", "foxglove.FrameTransforms"):
            items = msg.transforms if t == "foxglove.FrameTransforms" else [msg]
            return [
                PoseSample(
                    stamp_ns_of(tr.timestamp),
                    log_time_ns,
                    str(tr.parent_frame_id),
                    str(tr.child_frame_id),
                    pose_from_ros(tr.translation, tr.rotation),
                )
                for tr in items
            ]
        stamp, frame_id = _stamp_and_frame(msg)
        child = ""
        if t == "geometry_msgs/msg/PoseStamped" or t == "foxglove.PoseInFrame":
            pose = msg.pose
        elif t == "geometry_msgs/msg/PoseWithCovarianceStamped":
            pose = msg.pose.pose
        elif t == "nav_msgs/msg/Odometry":
            pose = msg.pose.pose
            child = str(msg.child_frame_id)
        elif t == "foxglove.PosesInFrame":
            poses = list(msg.poses)
            if not poses:
                return []
            pose = poses[-1]
        else:
            raise CorruptMessageError(f"{t} is not a pose type")
        return [
            PoseSample(
                stamp, log_time_ns, frame_id, child, pose_from_ros(pose.position, pose.orientation)
            )
        ]
    except GeometryError as err:
        raise CorruptMessageError(f"invalid pose in {t}: {err.message}") from err
    except (AttributeError, TypeError, ValueError, OverflowError) as err:  # damaged fields
        raise CorruptMessageError(f"{t} with unusable fields: {err}") from err


class TfBuffer:
    """Latest transform per edge of the TF tree; looks up ``parent_from_child`` along the tree.

    Enough for recordings: each dynamic update on the chain gives one sample at its stamp,
    composed with the latest values of the other edges (static ones exact).
    """

    def __init__(self) -> None:
        self._edges: dict[str, tuple[str, Pose]] = {}  # child -> (parent, parent_from_child)

    def add(self, sample: PoseSample) -> None:
        self._edges[sample.child_frame_id] = (sample.frame_id, sample.parent_from_child)

    def frames(self) -> set[str]:
        return set(self._edges) | {p for p, _ in self._edges.values()}

    def _chain(self, frame: str) -> list[str]:
        """Frame, its parent, ..., up to the root."""
        out = [frame]
        while out[-1] in self._edges and len(out) < 256:
            out.append(self._edges[out[-1]][0])
        return out

    def ancestors(self, frame: str) -> list[str]:
        """The frame's parent, grandparent, ... up to the root (empty for a root or unknown frame)."""
        return self._chain(frame)[1:]

    def path_edges(self, parent: str, child: str) -> set[str] | None:
        """Child frames of the edges between the two frames; None when not connected."""
        a, b = self._chain(parent), self._chain(child)
        common = next((f for f in b if f in a), None)
        if common is None:
            return None
        return set(a[: a.index(common)]) | set(b[: b.index(common)])

    def _root_from(self, frame: str, root: str) -> Pose:
        pose = Pose.identity()
        while frame != root:
            parent, parent_from_child = self._edges[frame]
            pose = parent_from_child @ pose
            frame = parent
        return pose

    def lookup(self, parent: str, child: str) -> Pose | None:
        a, b = self._chain(parent), self._chain(child)
        common = next((f for f in b if f in a), None)
        if common is None:
            return None
        return self._root_from(parent, common).inverse() @ self._root_from(child, common)


__all__ = [
    "CAMERA_INFO_TYPES",
    "IMAGE_TYPES",
    "IMU_TYPES",
    "POSE_TYPES",
    "TF_TYPES",
    "CameraCache",
    "CorruptMessageError",
    "TfBuffer",
    "camera_from_fields",
    "decode_camera",
    "decode_image",
    "decode_imu",
    "decode_poses",
    "image_encoding",
    "make_decoder",
    "split_image",
]
