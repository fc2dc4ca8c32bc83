"""The results MCAP (the output contract, see DESIGN.md) and reading it back.

Channels (cdr; the header's profile is ``ros2`` unless non-ROS input channels are copied in):

- ``/logproc/camera_pose`` ``geometry_msgs/msg/PoseStamped``, frame ``map``, world_from_cam of
  each localized frame; ``header.stamp`` and ``log_time`` are the source image's.
- ``/logproc/localization`` ``logproc/msg/LocalizationResult`` (``schemas/LocalizationResult.msg``,
  the single source of truth, registered from there), one per input frame, localized or not.
- ``/tf`` ``tf2_msgs/msg/TFMessage`` ``map -> <camera frame>`` per localized frame.
- ``/logproc/camera_pose_covariance`` ``geometry_msgs/msg/PoseWithCovarianceStamped``: the
  same poses with their covariance, where the stage that found them gives one.

Beside them, for Foxglove (its ROS 2 schemas, ``schemas/foxglove_msgs/``) and scripts:

- ``/logproc/trajectory`` ``foxglove_msgs/msg/PosesInFrame``: every localized pose in frame
  ``map``, in one message at the first result's log_time (the 3-D panel shows the whole path).
- ``/logproc/events`` ``logproc/msg/LocalizationEvent`` (``schemas/LocalizationEvent.msg``) and
  ``/logproc/log`` ``foxglove_msgs/msg/Log`` (WARNING): one message per failed stretch (a run of
  consecutive frames without a pose: start, end, frames, reason) at its first frame's
  log_time. Foxglove's timeline events live in its data platform, not in a file: the Log panel
  lists these (a click seeks there), and a State Transitions panel on
  ``/logproc/localization.status_name`` draws the stretches along the timeline.
- with ``annotations``: ``/logproc/keypoints`` and ``/logproc/inliers``
  ``foxglove_msgs/msg/ImageAnnotations`` (points over the image, stamped as the image) and
  ``/logproc/matches`` ``visualization_msgs/msg/Marker`` (LINE_LIST, camera centre -> matched
  map point, at most :data:`MAX_MATCH_LINES`).
- optionally every input channel copied through unchanged (schema, encoding, bytes,
  ``log_time``, ``publish_time``, sequence): the annotated recording.
- metadata records (config, versions, per-stage timings) as given, plus ``logproc.results``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import logproc
from logproc import __version__
from logproc.errors import RecordingError, WriterError
from logproc.geometry import COLMAP_PIXEL_OFFSET, FloatArray, Pose
from logproc.io import _ros
from logproc.io.recording import Recording
from logproc.io.writer import RecordingWriter, mcap_profile
from logproc.records import LocalizationResult, LocalizationStatus

RESULT_TYPE = "logproc/msg/LocalizationResult"
POSE_TOPIC = "/logproc/camera_pose"
POSE_COVARIANCE_TOPIC = "/logproc/camera_pose_covariance"
LOCALIZATION_TOPIC = "/logproc/localization"
TF_TOPIC = "/tf"
TRAJECTORY_TOPIC = "/logproc/trajectory"
EVENTS_TOPIC = "/logproc/events"
LOG_TOPIC = "/logproc/log"
KEYPOINTS_TOPIC = "/logproc/keypoints"
INLIERS_TOPIC = "/logproc/inliers"
MATCHES_TOPIC = "/logproc/matches"
MAP_FRAME = "map"
EVENT_TYPE = "logproc/msg/LocalizationEvent"
#: Foxglove's ROS 2 types logproc writes, dependencies first (``schemas/foxglove_msgs/``).
FOXGLOVE_TYPES = (
    "Color",
    "Point2",
    "KeyValuePair",
    "CircleAnnotation",
    "PointsAnnotation",
    "TextAnnotation",
    "ImageAnnotations",
    "PosesInFrame",
    "Log",
)
#: At most this many match lines per frame on ``/logproc/matches``.
MAX_MATCH_LINES = 300
#: RGBA 0..1, as the Rerun entities colour them (logproc.viz.entities).
KEYPOINT_RGBA = (1.0, 220 / 255, 0.0, 1.0)
INLIER_RGBA = (46 / 255, 204 / 255, 64 / 255, 1.0)


def schema_path(name: str = "LocalizationResult.msg") -> Path:
    """A file of ``schemas/`` next to the package (the single source of truth)."""
    return Path(logproc.__file__).resolve().parents[1] / "schemas" / name


def _read_schema(name: str) -> str:
    path = schema_path(name)
    try:
        return path.read_text()
    except OSError as err:
        raise WriterError(
            f"cannot read the schema {name}",
            path=path,
            hint="reinstall logproc from its source tree",
        ) from err


def result_msgdef() -> str:
    return _read_schema("LocalizationResult.msg")


@dataclass(frozen=True)
class FrameAnnotations:
    """What a frame was localized from, for display: all keypoints (N, 2) and the PnP inliers'
    pixels (M, 2), OpenCV convention (centre of the top-left pixel at 0, 0), and the map points
    (M, 3) the inliers matched."""

    keypoints_xy: FloatArray | None = None
    inliers_xy: FloatArray | None = None
    inlier_points_xyz: FloatArray | None = None


@dataclass(frozen=True)
class FailedStretch:
    """Consecutive frames (by frame index) without a pose."""

    frames: tuple[LocalizationResult, ...]

    @property
    def first(self) -> LocalizationResult:
        return self.frames[0]

    @property
    def last(self) -> LocalizationResult:
        return self.frames[-1]

    @property
    def reason(self) -> str:
        stages = ", ".join(sorted({r.stage for r in self.frames}))
        inliers = max(r.num_inliers for r in self.frames)
        matches = max(r.num_matches for r in self.frames)
        return f"no pose from {stages}: at most {inliers} inliers of {matches} matches"

    def text(self) -> str:
        """One line: which frames, how long, why."""
        n = len(self.frames)
        span = f"frame {self.first.frame_index}" if n == 1 else (
            f"frames {self.first.frame_index}-{self.last.frame_index}"
        )
        seconds = (self.last.stamp_ns - self.first.stamp_ns) / 1e9
        return f"localization failed for {n} frame(s), {span} ({seconds:.2f} s): {self.reason}"


def failed_stretches(results: Iterable[LocalizationResult]) -> list[FailedStretch]:
    """Maximal runs of consecutive failed results, in frame-index order."""
    out: list[FailedStretch] = []
    run: list[LocalizationResult] = []
    for r in sorted(results, key=lambda r: r.frame_index):
        if r.status is LocalizationStatus.FAILED:
            run.append(r)
        elif run:
            out.append(FailedStretch(tuple(run)))
            run = []
    if run:
        out.append(FailedStretch(tuple(run)))
    return out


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
        has_covariance=r.covariance is not None,
        covariance=np.asarray(r.covariance if r.covariance is not None else np.zeros(36), dtype=np.float64),
    )


class _ResultChannels:
    """Writes each result's messages (and the trajectory, events, annotations) at its time."""

    def __init__(
        self,
        w: RecordingWriter,
        ordered: Sequence[LocalizationResult],
        annotations: Mapping[int, FrameAnnotations],
    ) -> None:
        self.w = w
        self.t = w.types
        self.ordered = ordered
        self.annotations = annotations
        self.stretches = {s.first.frame_index: s for s in failed_stretches(ordered)}
        self.trajectory_written = False

    def write(self, r: LocalizationResult) -> None:
        w, t = self.w, self.t
        if not self.trajectory_written:
            self.trajectory_written = True
            self._trajectory(r.log_time_ns)
        w.write_ros(LOCALIZATION_TOPIC, RESULT_TYPE, _result_message(w, r), r.log_time_ns)
        stretch = self.stretches.get(r.frame_index)
        if stretch is not None and stretch.first is r:
            self._event(stretch)
        note = self.annotations.get(r.frame_index)
        if note is not None:
            self._annotations(r, note)
        if r.world_from_cam is None:
            return
        header = _ros.ros_header(2, r.stamp_ns, MAP_FRAME)
        w.write_ros(
            POSE_TOPIC,
            "geometry_msgs/msg/PoseStamped",
            t["geometry_msgs/msg/PoseStamped"](
                header=header, pose=_ros.ros_pose(2, r.world_from_cam)
            ),
            r.log_time_ns,
        )
        if r.covariance is not None:
            w.write_ros(
                POSE_COVARIANCE_TOPIC,
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                t["geometry_msgs/msg/PoseWithCovarianceStamped"](
                    header=header,
                    pose=t["geometry_msgs/msg/PoseWithCovariance"](
                        pose=_ros.ros_pose(2, r.world_from_cam),
                        covariance=np.asarray(r.covariance, dtype=np.float64),
                    ),
                ),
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

    def _trajectory(self, log_time_ns: int) -> None:
        localized = [r for r in self.ordered if r.world_from_cam is not None]
        if not localized:
            return
        localized.sort(key=lambda r: r.frame_index)
        msg = self.t["foxglove_msgs/msg/PosesInFrame"](
            timestamp=_ros.ros_time(2, localized[0].stamp_ns),
            frame_id=MAP_FRAME,
            poses=[_ros.ros_pose(2, r.world_from_cam) for r in localized if r.world_from_cam],
        )
        self.w.write_ros(TRAJECTORY_TOPIC, "foxglove_msgs/msg/PosesInFrame", msg, log_time_ns)

    def _event(self, s: FailedStretch) -> None:
        t, log_time = self.t, s.first.log_time_ns
        event = t[EVENT_TYPE](
            header=_ros.ros_header(2, s.first.stamp_ns, MAP_FRAME),
            start=_ros.ros_time(2, s.first.stamp_ns),
            end=_ros.ros_time(2, s.last.stamp_ns),
            first_frame_index=s.first.frame_index,
            last_frame_index=s.last.frame_index,
            num_frames=len(s.frames),
            kind="localization_failed",
            reason=s.reason,
        )
        self.w.write_ros(EVENTS_TOPIC, EVENT_TYPE, event, log_time)
        log = t["foxglove_msgs/msg/Log"](
            timestamp=_ros.ros_time(2, s.first.stamp_ns),
            level=t["foxglove_msgs/msg/Log"].WARNING,
            message=s.text(),
            name="logproc",
            file="",
            line=0,
        )
        self.w.write_ros(LOG_TOPIC, "foxglove_msgs/msg/Log", log, log_time)

    def _color(self, rgba: tuple[float, float, float, float]) -> Any:
        r, g, b, a = rgba
        return self.t["foxglove_msgs/msg/Color"](r=r, g=g, b=b, a=a)

    def _points(self, r: LocalizationResult, pixels: FloatArray, rgba: Any, size: float) -> Any:
        t = self.t
        stamp = _ros.ros_time(2, r.stamp_ns)
        xy = np.asarray(pixels, dtype=np.float64).reshape(-1, 2) + COLMAP_PIXEL_OFFSET
        points = t["foxglove_msgs/msg/PointsAnnotation"](
            timestamp=stamp,
            type=t["foxglove_msgs/msg/PointsAnnotation"].POINTS,
            points=[t["foxglove_msgs/msg/Point2"](x=float(x), y=float(y)) for x, y in xy],
            outline_color=self._color(rgba),
            outline_colors=[],
            fill_color=self._color(rgba),
            thickness=size,
            metadata=[],
        )
        return t["foxglove_msgs/msg/ImageAnnotations"](
            timestamp=stamp, circles=[], points=[points], texts=[], metadata=[]
        )

    def _annotations(self, r: LocalizationResult, note: FrameAnnotations) -> None:
        w, t, kind = self.w, self.t, "foxglove_msgs/msg/ImageAnnotations"
        if note.keypoints_xy is not None:
            msg = self._points(r, note.keypoints_xy, KEYPOINT_RGBA, 3.0)
            w.write_ros(KEYPOINTS_TOPIC, kind, msg, r.log_time_ns)
        if note.inliers_xy is not None:
            msg = self._points(r, note.inliers_xy, INLIER_RGBA, 5.0)
            w.write_ros(INLIERS_TOPIC, kind, msg, r.log_time_ns)
        if note.inlier_points_xyz is None or r.world_from_cam is None:
            return
        pts = np.asarray(note.inlier_points_xyz, dtype=np.float64).reshape(-1, 3)
        if len(pts) > MAX_MATCH_LINES:  # evenly spread over the inliers
            pts = pts[np.linspace(0, len(pts) - 1, MAX_MATCH_LINES).round().astype(int)]
        cx, cy, cz = (float(v) for v in r.world_from_cam.translation)
        point = t["geometry_msgs/msg/Point"]
        line_points = []
        for x, y, z in pts:
            line_points += [point(x=cx, y=cy, z=cz), point(x=float(x), y=float(y), z=float(z))]
        marker_type = t["visualization_msgs/msg/Marker"]
        red, green, blue, alpha = INLIER_RGBA
        marker = marker_type(
            header=_ros.ros_header(2, r.stamp_ns, MAP_FRAME),
            ns="logproc/matches",
            id=0,
            type=marker_type.LINE_LIST,
            action=marker_type.ADD,
            pose=_ros.ros_pose(2, Pose.identity()),
            scale=t["geometry_msgs/msg/Vector3"](x=0.002, y=0.0, z=0.0),
            color=t["std_msgs/msg/ColorRGBA"](r=red, g=green, b=blue, a=alpha),
            lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            frame_locked=False,
            points=line_points,
            colors=[],
            texture_resource="",
            texture=t["sensor_msgs/msg/CompressedImage"](
                header=_ros.ros_header(2, 0, ""), format="", data=np.zeros(0, np.uint8)
            ),
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
            mesh_use_embedded_materials=False,
        )
        w.write_ros(MATCHES_TOPIC, "visualization_msgs/msg/Marker", marker, r.log_time_ns)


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
    annotations: Mapping[int, FrameAnnotations] | None = None,
) -> None:
    """Write the results MCAP (temp file + rename); see the module docstring for its channels.

    ``annotations`` (by frame index) adds the keypoint, inlier and match channels.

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
        w.register_msgdef(EVENT_TYPE, _read_schema("LocalizationEvent.msg"))
        for name in FOXGLOVE_TYPES:
            w.register_msgdef(
                f"foxglove_msgs/msg/{name}", _read_schema(f"foxglove_msgs/{name}.msg")
            )
        channels = _ResultChannels(w, ordered, annotations or {})
        w.write_metadata("logproc.results", info)
        for name, record in (metadata or {}).items():
            w.write_metadata(name, dict(record))
        k = 0
        converters: dict[int, Ros1ToRos2] = {}
        if copy_input is not None:
            for msg in copy_input.raw_messages():
                while k < len(ordered) and ordered[k].log_time_ns <= msg.log_time_ns:
                    channels.write(ordered[k])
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
            channels.write(r)


def read_results(path: str | Path) -> list[LocalizationResult]:
    """The LocalizationResult messages of a results MCAP, in log_time order."""
    from logproc.io.mcap_format import looks_like_mcap
    from logproc.io.mcap_source import McapSource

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
                    covariance=tuple(float(x) for x in m.covariance)
                    if pose is not None and getattr(m, "has_covariance", False)
                    else None,
                )
            )
        if source.report.truncated:
            raise RecordingError(
                f"results file is truncated ({source.report.truncation_note})", path=path
            )
        return out
    finally:
        source.close()


def read_annotations(path: str | Path) -> dict[int, FrameAnnotations]:
    """The keypoint, inlier and match channels of a results MCAP, by ``header.stamp`` (ns);
    pixels back in OpenCV's convention. Empty when the file has none."""
    from logproc.io.mcap_source import McapSource

    topics = (KEYPOINTS_TOPIC, INLIERS_TOPIC, MATCHES_TOPIC)
    found: dict[int, dict[str, FloatArray]] = {}
    source = McapSource(Path(path))
    try:
        ids = {c.id for c in source.channels() if c.topic in topics}
        for msg in source.messages(ids) if ids else iter(()):
            m = source.decoder(msg.channel)(msg.data)
            if msg.topic == MATCHES_TOPIC:
                stamp = _ros.stamp_ns_of(m.header.stamp)
                ends = [(p.x, p.y, p.z) for p in list(m.points)[1::2]]
                found.setdefault(stamp, {})["inlier_points_xyz"] = np.array(ends).reshape(-1, 3)
                continue
            stamp = _ros.stamp_ns_of(m.timestamp)
            xy = [(p.x, p.y) for a in m.points for p in a.points]
            key = "keypoints_xy" if msg.topic == KEYPOINTS_TOPIC else "inliers_xy"
            found.setdefault(stamp, {})[key] = (
                np.array(xy, dtype=np.float64).reshape(-1, 2) - COLMAP_PIXEL_OFFSET
            )
    finally:
        source.close()
    return {stamp: FrameAnnotations(**parts) for stamp, parts in found.items()}
