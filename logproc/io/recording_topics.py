"""An open recording's channels: the topic list, detection and selection of the camera,
camera-info, IMU and pose topics, the intrinsics, and raw message access.
:class:`~logproc.io.recording.Recording` adds the decoded streams on top."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logproc.errors import GeometryError, RecordingError
from logproc.geometry import Camera
from logproc.io.base import (
    ChannelInfo,
    DetectedTopics,
    RawMessage,
    ReadReport,
    Source,
    TopicInfo,
)
from logproc.io.decode import (
    CAMERA_INFO_TYPES,
    IMAGE_TYPES,
    IMU_TYPES,
    POSE_TYPES,
    TF_TYPES,
    CorruptMessageError,
    TfBuffer,
    decode_camera,
    decode_poses,
    image_encoding,
    split_image,
)
from logproc.io.imu_merge import split_imu_pair

if TYPE_CHECKING:
    from logproc.io.recording import ReadOptions

INTRINSICS_HINT = (
    "pass the camera-info topic (camera_info_topic= / --camera-info-topic TOPIC) or a "
    "calibration file (calibration_file= / --calibration FILE, YAML in the ROS camera_info format)"
)


class RecordingTopics:
    """The channels of an open recording and the streams picked from them (see
    :func:`~logproc.io.recording.open_recording`)."""

    def __init__(self, source: Source, options: ReadOptions) -> None:
        self.path = Path(source.path)
        self.kind = source.kind
        self.options = options
        self._source = source
        self._report: ReadReport = source.report
        self._camera: Camera | None = None
        self._dropped_keys: set[tuple[int | None, int | None, str]] = set()
        self._channels = list(source.channels())
        self._static_tf: TfBuffer | None = None
        self._camera_frame: str | None = None
        if source.message_count() == 0:
            if self._report.truncated:
                raise RecordingError(
                    "truncated before the first complete message: nothing to read",
                    path=self.path,
                    hint=self._report.truncation_note,
                )
            raise RecordingError(f"empty recording: it holds no messages{self._cause()}", path=self.path)
        self._detected = self._detect()

    def _topic_channels(self, topic: str) -> list[ChannelInfo]:
        return [c for c in self._channels if c.topic == topic]

    def _topics_of(self, types: Iterable[str]) -> list[str]:
        wanted = set(types)
        return sorted({c.topic for c in self._channels if c.msgtype in wanted})

    def _messages(self, topics: Iterable[str]) -> Iterator[RawMessage]:
        ids = {c.id for t in topics for c in self._topic_channels(t)}
        if not ids:
            return iter(())
        return self._source.messages(ids, self.options.start_ns, self.options.end_ns)

    def _decoder(self, channel: ChannelInfo) -> Callable[[bytes], Any]:
        return self._source.decoder(channel)  # type: ignore[no-any-return]

    # -- topics and detection ---------------------------------------------------------------

    def topics(self) -> list[TopicInfo]:
        """Every topic: normalized type, count, message encoding, first/last log_time."""
        stats = self._source.topic_stats()
        out: list[TopicInfo] = []
        for topic in sorted({c.topic for c in self._channels}):
            chans = self._topic_channels(topic)
            counts = [stats.get(c.id, (0, None, None)) for c in chans]
            firsts = [s[1] for s in counts if s[1] is not None]
            lasts = [s[2] for s in counts if s[2] is not None]
            out.append(
                TopicInfo(
                    name=topic,
                    msgtype=chans[0].msgtype,
                    count=sum(s[0] for s in counts),
                    encoding=chans[0].message_encoding,
                    schema_name=chans[0].schema_name,
                    first_log_time_ns=min(firsts) if firsts else None,
                    last_log_time_ns=max(lasts) if lasts else None,
                )
            )
        return out

    def message_count(self) -> int:
        return self._source.message_count()

    def container_details(self) -> dict[str, str]:
        """MCAP: ``profile`` and ``library`` of its header; bags: nothing."""
        out = {}
        for key in ("profile", "library"):
            value = getattr(self._source, key, None)
            if isinstance(value, str):
                out[key] = value
        return out

    def metadata(self) -> dict[str, dict[str, str]]:
        """MCAP metadata records (ROS 2 bags: custom_data), by name."""
        return self._source.metadata()

    def _pick(
        self, what: str, option: str, explicit: str | None, types: Sequence[str]
    ) -> str | None:
        candidates = self._topics_of(types)
        if explicit is not None:
            chans = self._topic_channels(explicit)
            if not chans:
                listed = ", ".join(candidates) if candidates else "none"
                raise RecordingError(
                    f"topic {explicit} is not in the recording ({what} topics: {listed})",
                    path=self.path,
                    hint=f"pass one of them as {option}",
                )
            if chans[0].msgtype not in types:
                raise RecordingError(
                    f"topic {explicit} is {chans[0].msgtype}, not a {what} type",
                    path=self.path,
                    hint=f"{what} types: {', '.join(types)}",
                )
            return explicit
        if len(candidates) == 1:
            return candidates[0]
        return None

    def _detect(self) -> DetectedTopics:
        o = self.options
        cam_types = list(IMAGE_TYPES)
        camera = self._pick("camera", "camera_topic= / --camera-topic", o.camera_topic, cam_types)
        info_candidates = self._topics_of(CAMERA_INFO_TYPES)
        info = self._pick(
            "camera-info",
            "camera_info_topic= / --camera-info-topic",
            o.camera_info_topic,
            CAMERA_INFO_TYPES,
        )
        if info is None and camera is not None and len(info_candidates) > 1:
            info = _sibling(camera, info_candidates)
        imu = self._pick("IMU", "imu_topic= / --imu-topic", o.imu_topic, IMU_TYPES)
        imu_candidates = self._topics_of(IMU_TYPES)
        imu_accel = None
        if imu is None and o.imu_topic is None:
            pair = split_imu_pair(imu_candidates)
            if pair is not None:
                imu_accel, imu = pair
        poses = self._topics_of(POSE_TYPES)
        if o.pose_topic is not None:
            self._pick("pose", "pose_topic= / --pose-topic", o.pose_topic, [*POSE_TYPES, *TF_TYPES])
        return DetectedTopics(
            camera=camera,
            camera_info=info,
            imu=imu,
            poses=poses,
            tf=self._topics_of(TF_TYPES),
            camera_candidates=self._topics_of(cam_types),
            camera_info_candidates=info_candidates,
            imu_candidates=imu_candidates,
            imu_accel=imu_accel,
        )

    def detected(self) -> DetectedTopics:
        """Camera / intrinsics / IMU / pose topics (see :class:`DetectedTopics`)."""
        return self._detected

    def _need(self, what: str, option: str, topic: str | None, candidates: list[str]) -> str:
        if topic is not None:
            return topic
        if not candidates:
            types = {c.topic: c.msgtype for c in self._channels}
            listed = ", ".join(f"{t} ({m})" for t, m in sorted(types.items())[:12])
            raise RecordingError(
                f"no {what} topic in the recording (topics: {listed})", path=self.path
            )
        raise RecordingError(
            f"several {what} topics: {', '.join(candidates)}",
            path=self.path,
            hint=f"choose one with {option}",
        )

    def camera_topic(self) -> str:
        """The camera topic frames come from (RecordingError when ambiguous or missing)."""
        d = self._detected
        return self._need("camera", "camera_topic= / --camera-topic", d.camera, d.camera_candidates)

    def camera_frame_id(self) -> str:
        """The camera frame's name (the first image's ``header.frame_id``; "" when unknown)."""
        if self._camera_frame is None:
            self._camera_frame = ""
            try:
                topic = self.camera_topic()
            except RecordingError:
                return ""
            msg = self.first_message(topic)
            if msg is not None:
                try:
                    _stamp, frame_id, _pixels = split_image(msg.channel, msg.data, self._decoder(msg.channel))
                except CorruptMessageError:
                    frame_id = ""
                self._camera_frame = str(frame_id)
        return self._camera_frame

    def static_tf(self) -> TfBuffer:
        """The static transforms (TF topics named ``*static*``, whole recording: they hold at
        every time), loaded once."""
        if self._static_tf is None:
            buffer = TfBuffer()
            topics = [t for t in self._detected.tf if "static" in t]
            ids = {c.id for t in topics for c in self._topic_channels(t)}
            for msg in self._source.messages(ids) if ids else iter(()):
                try:
                    samples = decode_poses(msg.channel, msg.data, self._decoder(msg.channel), msg.log_time_ns)
                except (CorruptMessageError, AttributeError):
                    self._report.corrupt_messages += 1
                    continue
                for sample in samples:
                    buffer.add(sample)
            self._static_tf = buffer
        return self._static_tf

    def _note(self, text: str) -> None:
        """A warning for the read report (once: several passes meet the same thing)."""
        if text not in self._report.notes:
            self._report.notes.append(text)

    # -- intrinsics -------------------------------------------------------------------------

    def camera(self) -> Camera:
        """Intrinsics: the calibration file if given, else the first camera-info message."""
        if self._camera is not None:
            return self._camera
        if self.options.calibration_file is not None:
            from logproc.io.calibration import read_calibration

            self._camera = read_calibration(self.options.calibration_file)
            return self._camera
        topic = self._detected.camera_info
        if topic is None:
            candidates = self._detected.camera_info_candidates
            found = f" (camera-info topics: {', '.join(candidates)})" if candidates else ""
            raise RecordingError(
                f"no intrinsics found{found}{self._cause()}", path=self.path, hint=INTRINSICS_HINT
            )
        ids = {c.id for c in self._topic_channels(topic)}
        for msg in self._source.messages(ids):
            try:
                cam = decode_camera(msg.channel, msg.data, self._decoder(msg.channel))
            except (CorruptMessageError, GeometryError):
                self._report.corrupt_messages += 1
                continue
            if cam is not None:
                self._camera = cam
                return cam
        raise RecordingError(
            f"no usable intrinsics on {topic} (no message with a non-zero camera matrix)"
            f"{self._cause()}",
            path=self.path,
            hint=INTRINSICS_HINT,
        )

    def _cause(self) -> str:
        """What the read lost so far, for an error that may be its consequence ("" if none)."""
        if not self._report.has_losses():
            return ""
        return "; the read lost data: " + "; ".join(self._report.warnings()[:2])

    def _camera_or_none(self) -> Camera | None:
        try:
            return self.camera()
        except RecordingError:
            return None

    # -- raw messages -----------------------------------------------------------------------

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Every message as stored (time range applied), for copy-through."""
        ids = None if topics is None else {c.id for t in topics for c in self._topic_channels(t)}
        return self._source.messages(ids, self.options.start_ns, self.options.end_ns)

    def typestore_for(self, channel: ChannelInfo) -> Any:
        """The rosbags typestore that decodes a ``cdr`` / ``ros1`` channel."""
        return self._source.typestore_for(channel)  # type: ignore[attr-defined]

    def first_message(self, topic: str) -> RawMessage | None:
        ids = {c.id for c in self._topic_channels(topic)}
        return next(iter(self._source.messages(ids)), None) if ids else None

    def image_encoding(self, topic: str) -> str:
        """Image encoding / compressed format of the topic's first message ('?' if unknown)."""
        msg = self.first_message(topic)
        if msg is None:
            return "?"
        return image_encoding(msg.channel, msg.data, self._decoder(msg.channel))

    def report(self) -> ReadReport:
        """Counts of what was lost or skipped so far (truncation is known at open)."""
        return self._report


def _sibling(camera_topic: str, info_topics: list[str]) -> str | None:
    """The camera-info topic sharing the longest namespace with the camera topic (unique)."""

    def shared(a: str, b: str) -> int:
        n = 0
        for x, y in zip(a.strip("/").split("/"), b.strip("/").split("/"), strict=False):
            if x != y:
                break
            n += 1
        return n

    scores = sorted(((shared(camera_topic, t), t) for t in info_topics), reverse=True)
    if scores and scores[0][0] > 0 and (len(scores) == 1 or scores[1][0] < scores[0][0]):
        return scores[0][1]
    return None
