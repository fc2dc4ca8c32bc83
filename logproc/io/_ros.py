"""ROS message plumbing shared by the readers and writers: typestores and type names.

rosbags spells every type ``pkg/msg/Name`` (ROS 1 types too); ROS 1 schemas in MCAP and bag
connection headers say ``pkg/Name``. :func:`normalize_msgtype` maps both to the rosbags form.
"""

from __future__ import annotations

import functools
from typing import Any

from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from logproc.geometry import Pose, join_stamp, split_stamp

#: Typestores: message definitions for writing, fallback for bags without embedded definitions.
ROS1_STORE = Stores.ROS1_NOETIC
ROS2_STORE = Stores.ROS2_HUMBLE


#: rosbags' noetic store lacks tf2_msgs; its ROS 1 definition (md5 94810edda583a504dfda3829e70d7eec).
_ROS1_TF_MESSAGE = "geometry_msgs/TransformStamped[] transforms\n"


@functools.cache
def typestore(ros_version: int) -> Typestore:
    """The default typestore of a ROS version (1: noetic, 2: humble). Shared: do not register into it."""
    return fresh_typestore(ros_version)


def fresh_typestore(ros_version: int) -> Typestore:
    """A typestore of its own, safe to register custom types into."""
    store = get_typestore(ROS1_STORE if ros_version == 1 else ROS2_STORE)
    if ros_version == 1:
        from rosbags.typesys import get_types_from_msg

        store.register(get_types_from_msg(_ROS1_TF_MESSAGE, "tf2_msgs/msg/TFMessage"))
    return store


def normalize_msgtype(name: str) -> str:
    """``sensor_msgs/Image`` or ``sensor_msgs/msg/Image`` -> ``sensor_msgs/msg/Image``.

    Names that are not ``pkg/Name`` (e.g. ``foxglove.RawImage``) are returned unchanged.
    """
    parts = name.strip().split("/")
    if len(parts) == 2 and parts[0] and parts[1]:
        return f"{parts[0]}/msg/{parts[1]}"
    return name.strip()


def ros_time(ros_version: int, stamp_ns: int) -> Any:
    """A ``builtin_interfaces/msg/Time`` of the typestore."""
    sec, nanosec = split_stamp(stamp_ns)
    return typestore(ros_version).types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def ros_header(ros_version: int, stamp_ns: int, frame_id: str, seq: int = 0) -> Any:
    types = typestore(ros_version).types
    stamp = ros_time(ros_version, stamp_ns)
    if ros_version == 1:
        return types["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame_id)
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def stamp_ns_of(stamp: Any) -> int:
    """Nanoseconds of a ROS Time (``sec``/``nanosec``) or protobuf Timestamp (``seconds``/``nanos``)."""
    if hasattr(stamp, "nanosec"):
        return join_stamp(stamp.sec, stamp.nanosec)
    if hasattr(stamp, "nsec"):  # Foxglove JSON time
        return join_stamp(stamp.sec, stamp.nsec)
    return join_stamp(getattr(stamp, "seconds", 0), getattr(stamp, "nanos", 0))


def ros_pose(ros_version: int, pose: Pose) -> Any:
    """A ``geometry_msgs/msg/Pose`` (position + orientation, quaternion xyzw)."""
    types = typestore(ros_version).types
    x, y, z = (float(v) for v in pose.translation)
    qx, qy, qz, qw = (float(v) for v in pose.quat_xyzw)
    return types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=x, y=y, z=z),
        orientation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
    )


def ros_transform(ros_version: int, pose: Pose) -> Any:
    """A ``geometry_msgs/msg/Transform`` (translation + rotation, quaternion xyzw)."""
    types = typestore(ros_version).types
    x, y, z = (float(v) for v in pose.translation)
    qx, qy, qz, qw = (float(v) for v in pose.quat_xyzw)
    return types["geometry_msgs/msg/Transform"](
        translation=types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
        rotation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
    )


def pose_from_ros(position: Any, orientation: Any) -> Pose:
    """From any message with ``x y z`` position/translation and ``x y z w`` orientation."""
    return Pose.from_quat_xyzw(
        (orientation.x, orientation.y, orientation.z, orientation.w),
        (position.x, position.y, position.z),
    )
