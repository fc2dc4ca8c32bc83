"""The results MCAP (the output contract, see DESIGN.md) and reading it back.

Channels (cdr; the header's profile is ``ros2`` unless non-ROS input channels are copied in):

- ``/logproc/camera_pose`` ``geometry_msgs/msg/PoseStamped``, frame ``map``, world_from_cam of
  each localized frame; ``header.stamp`` and ``log_time`` are the source image's.
- ``/logproc/localization`` ``logproc/msg/LocalizationResult`` (``schemas/LocalizationResult.msg``,
  the single source of truth, registered from there), one per input frame, localized or not.
- ``/tf`` ``tf2_msgs/msg/TFMessage`` ``map -> <camera frame>`` per localized frame.
- optionally every input channel copied through unchanged (schema, encoding, bytes,
  ``log_time``, ``publish_time``, sequence): the annotated recording.
- metadata records (config, versions, per-stage timings) as given, plus ``logproc.results``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import logproc
from logproc import __version__
from logproc.errors import RecordingError, WriterError
from logproc.geometry import Pose
from logproc.io import _ros
from logproc.io.recording import Recording
from logproc.io.writer import RecordingWriter, mcap_profile
from logproc.records import LocalizationResult, LocalizationStatus

RESULT_TYPE = "logproc/msg/LocalizationResult"
POSE_TOPIC = "/logproc/camera_pose"
LOCALIZATION_TOPIC = "/logproc/localization"
TF_TOPIC = "/tf"
MAP_FRAME = "map"


def schema_path() -> Path:
    """``schemas/LocalizationResult.msg`` next to the package (the single source of truth)."""
    return Path(logproc.__file__).resolve().parents[1] / "schemas" / "LocalizationResult.msg"


def result_msgdef() -> str:
    path = schema_path()
    try:
        return path.read_text()
    except OSError as err:
        raise WriterError(
            "cannot read the LocalizationResult schema",
            path=path,
            hint="reinstall logproc from its source tree",
        ) from err


def _result_message(w: RecordingWriter, r: LocalizationResult) -> Any:
    t = w.types
    pose = r.world_from_cam
    return t[RESULT_TYPE](
        header=_ros.ros_header(2, r.stamp_ns, MAP_FRAME),
        status=r.status.code,
        status_name=r.status.value,
        stage=r.stage,
        frame_index=r.frame_index,
        num_inliers=r.num_inliers,
        num_matches=r.num_matches,
        has_pose=pose is not None,
        pose=_ros.ros_pose(2, pose if pose is not None else Pose.identity()),
        camera_frame_id=r.camera_frame_id,
    )


def _write_result(w: RecordingWriter, r: LocalizationResult) -> None:
    t = w.types
    w.write_ros(LOCALIZATION_TOPIC, RESULT_TYPE, _result_message(w, r), r.log_time_ns)
    if r.world_from_cam is None:
        return
    header = _ros.ros_header(2, r.stamp_ns, MAP_FRAME)
    w.write_ros(
        POSE_TOPIC,
        "geometry_msgs/msg/PoseStamped",
        t["geometry_msgs/msg/PoseStamped"](header=header, pose=_ros.ros_pose(2, r.world_from_cam)),
        r.log_time_ns,
    )
    tf = t["geometry_msgs/msg/TransformStamped"](
        header=header,
        child_frame_id=r.camera_frame_id,
        transform=_ros.ros_transform(2, r.world_from_cam),
    )
    w.write_ros(
        TF_TOPIC,
        "tf2_msgs/msg/TFMessage",
        t["tf2_msgs/msg/TFMessage"](transforms=[tf]),
        r.log_time_ns,
    )


class Ros1ToRos2:
    """ROS 1 messages -> ROS 2 cdr of the ROS 2 type (``Header.seq`` dropped, ``D`` -> ``d``, ...).

    rosbags' own bag converter does this (``rosbags.convert``); types unknown to ROS 2 keep their
    ROS 1 definition, serialized as cdr.
    """

    def __init__(self, rec: Recording, channel: Any) -> None:
        from rosbags.convert.converter import generate_message_converter

        src = rec.typestore_for(channel)
        msgtype = channel.msgtype
        ros2 = _ros.typestore(2)
        dst = ros2 if msgtype in ros2.types else src
        self.convert = generate_message_converter(
            src, dst, msgtype, msgtype, {}, src_is2=False, dst_is2=True
        )
        self.schema = dst.generate_msgdef(msgtype, ros_version=2)[0].encode()
        self.msgtype = msgtype


def write_results(
    path: str | Path,
    results: Iterable[LocalizationResult],
    *,
    copy_input: Recording | None = None,
    metadata: Mapping[str, Mapping[str, str]] | None = None,
    convert_ros1: bool = True,
) -> None:
    """Write the results MCAP (temp file + rename); see the module docstring for its channels.

    With ``copy_input``, every message of the input (its time range applied) is copied through,
    merged with the results in log_time order so that chunks stay local in time. Channels keep
    schema, encoding and bytes, except ``ros1``-encoded ones (ROS 1 bags, ROS 1 MCAPs): with
    ``convert_ros1`` (default) they become ROS 2 ``cdr`` of the ROS 2 type, so that the output
    stays a ROS 2 MCAP that rosbags and ROS 2 tools read (rosbags rejects ``ros1msg`` schemas).
    Protobuf / JSON channels (Foxglove inputs) are copied as they are; the file then mixes
    encodings and its header says profile ``""`` (the MCAP spec's choice for mixed files):
    Foxglove, Rerun, the mcap library and logproc read it, rosbags refuses it (it reads
    ``ros2``-profile MCAPs only). Without such channels the profile is ``ros2``.
    """
    path = Path(path)
    if copy_input is not None and path.resolve() == copy_input.path.resolve():
        raise WriterError(
            "the output would overwrite the input recording",
            path=path,
            hint="choose another -o path",
        )
    ordered = sorted(results, key=lambda r: (r.log_time_ns, r.frame_index))
    msgdef = result_msgdef()
    info = {
        "logproc_version": __version__,
        "schema": RESULT_TYPE,
        "schema_sha256": hashlib.sha256(msgdef.encode()).hexdigest(),
        "results": str(len(ordered)),
        "localized": str(sum(r.world_from_cam is not None for r in ordered)),
        "copied_input": "" if copy_input is None else copy_input.path.name,
    }
    encodings = {"cdr"}
    if copy_input is not None:
        encodings |= {
            "cdr" if convert_ros1 and t.encoding == "ros1" else t.encoding
            for t in copy_input.topics()
        }
    with RecordingWriter(
        path, "mcap-ros2", profile_metadata={"role": "results"}, profile=mcap_profile(encodings)
    ) as w:
        w.register_msgdef(RESULT_TYPE, msgdef)
        w.write_metadata("logproc.results", info)
        for name, record in (metadata or {}).items():
            w.write_metadata(name, dict(record))
        k = 0
        converters: dict[int, Ros1ToRos2] = {}
        if copy_input is not None:
            for msg in copy_input.raw_messages():
                while k < len(ordered) and ordered[k].log_time_ns <= msg.log_time_ns:
                    _write_result(w, ordered[k])
                    k += 1
                ch = msg.channel
                schema_name, schema_encoding, schema_data = (
                    ch.schema_name,
                    ch.schema_encoding,
                    ch.schema_data,
                )
                encoding, data = ch.message_encoding, msg.data
                if convert_ros1 and encoding == "ros1":
                    conv = converters.get(ch.id)
                    if conv is None:
                        conv = converters[ch.id] = Ros1ToRos2(copy_input, ch)
                    schema_name, schema_encoding, schema_data = conv.msgtype, "ros2msg", conv.schema
                    encoding, data = "cdr", bytes(conv.convert(data))
                w.write_raw(
                    ch.topic,
                    schema_name=schema_name,
                    schema_encoding=schema_encoding,
                    schema_data=schema_data,
                    message_encoding=encoding,
                    data=data,
                    log_time_ns=msg.log_time_ns,
                    publish_time_ns=msg.publish_time_ns,
                    sequence=msg.sequence,
                    channel_metadata=ch.metadata,
                )
        for r in ordered[k:]:
            _write_result(w, r)


def read_results(path: str | Path) -> list[LocalizationResult]:
    """The LocalizationResult messages of a results MCAP, in log_time order."""
    from logproc.io.mcap_source import McapSource, looks_like_mcap

    path = Path(path)
    if not path.is_file() or not looks_like_mcap(path):
        raise RecordingError(
            "not a results MCAP", path=path, hint="give the -o file of a logproc run"
        )
    source = McapSource(path)
    try:
        chans = [c for c in source.channels() if c.topic == LOCALIZATION_TOPIC]
        if not chans:
            raise RecordingError(
                f"no {LOCALIZATION_TOPIC} channel: not a logproc results file", path=path
            )
        out = []
        for msg in source.messages({c.id for c in chans}):
            m = source.decoder(msg.channel)(msg.data)
            status = LocalizationStatus.from_code(int(m.status))
            pose = _ros.pose_from_ros(m.pose.position, m.pose.orientation) if m.has_pose else None
            out.append(
                LocalizationResult(
                    frame_index=int(m.frame_index),
                    stamp_ns=_ros.stamp_ns_of(m.header.stamp),
                    log_time_ns=msg.log_time_ns,
                    status=status,
                    num_inliers=int(m.num_inliers),
                    num_matches=int(m.num_matches),
                    stage=str(m.stage),
                    world_from_cam=pose,
                    camera_frame_id=str(m.camera_frame_id),
                )
            )
        if source.report.truncated:
            raise RecordingError(
                f"results file is truncated ({source.report.truncation_note})", path=path
            )
        return out
    finally:
        source.close()
