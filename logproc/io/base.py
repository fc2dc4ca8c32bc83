"""What the container readers hand out: channels, raw messages, topic statistics, the read report.

A *source* (one per container kind: MCAP, ROS 1/2 bags) yields :class:`RawMessage` in
``log_time`` order; decoding into records happens in :mod:`logproc.io.decode`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, Protocol


@dataclass(frozen=True)
class ChannelInfo:
    """One channel (MCAP) / connection (bag): topic, schema and message encoding.

    ``msgtype`` is the normalized type name (``sensor_msgs/msg/Image``, ``foxglove.RawImage``);
    ``schema_name`` the name as stored.
    """

    id: int
    topic: str
    msgtype: str
    message_encoding: str  # cdr | ros1 | protobuf | json | ...
    schema_name: str
    schema_encoding: str  # ros2msg | ros2idl | ros1msg | protobuf | jsonschema | ""
    schema_data: bytes = field(repr=False)
    metadata: dict[str, str] = field(default_factory=dict)


class RawMessage(NamedTuple):
    """A message as stored: for copy-through into an output MCAP unchanged."""

    channel: ChannelInfo
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int

    @property
    def topic(self) -> str:
        return self.channel.topic


@dataclass(frozen=True)
class TopicInfo:
    """A topic's summary. Times are ``log_time`` (ns); ``None`` when the topic has no messages."""

    name: str
    msgtype: str
    count: int
    encoding: str
    schema_name: str
    first_log_time_ns: int | None
    last_log_time_ns: int | None

    @property
    def duration_s(self) -> float:
        if self.first_log_time_ns is None or self.last_log_time_ns is None:
            return 0.0
        return (self.last_log_time_ns - self.first_log_time_ns) / 1e9

    @property
    def rate_hz(self) -> float | None:
        """Mean rate from first to last message; None with fewer than two messages."""
        if self.count < 2 or self.duration_s <= 0:
            return None
        return (self.count - 1) / self.duration_s


@dataclass(frozen=True)
class DetectedTopics:
    """Which topics were recognized as camera / intrinsics / IMU / poses.

    A single field is the topic when exactly one candidate exists (or the one that was asked
    for), else None; ``*_candidates`` list every topic of a matching type. A split IMU (one
    accelerometer and one gyro topic, as RealSense records them) is one stream: ``imu`` is the
    gyro topic, ``imu_accel`` the accelerometer topic merged into it (None for a whole IMU).
    """

    camera: str | None
    camera_info: str | None
    imu: str | None
    poses: list[str]
    tf: list[str]
    camera_candidates: list[str]
    camera_info_candidates: list[str]
    imu_candidates: list[str]
    imu_accel: str | None = None


class DroppedFrame(NamedTuple):
    """A camera frame the reader could not hand out: its stamps where known, and why."""

    stamp_ns: int | None  # header stamp (None when the message could not be parsed)
    log_time_ns: int | None  # None when only the count of a loss is known
    reason: str


@dataclass
class ReadReport:
    """What went wrong while reading, counted (never silently dropped).

    ``lost_messages`` is exact for corrupt chunks of an indexed MCAP and an estimate from the
    average message size for a truncated one (``lost_estimated``). Camera frames that were
    skipped are listed one by one in ``dropped`` (with their stamps where known); frames known
    to be lost only by count (missing from an index, inside an unindexed bad chunk) are in
    ``lost_frames``. :meth:`frames_dropped` is the sum.
    """

    truncated: bool = False
    truncation_note: str = ""
    damaged: bool = False  # the file is unreadable past a damaged record (not cut short)
    recovered_messages: int = 0
    lost_messages: int = 0
    lost_estimated: bool = False
    corrupt_chunks: int = 0
    crc_errors: int = 0
    summary_damaged: bool = False
    corrupt_frames: int = 0
    corrupt_messages: int = 0
    decimated_frames: int = 0
    duplicate_stamps: dict[str, int] = field(default_factory=dict)
    out_of_order_stamps: dict[str, int] = field(default_factory=dict)
    zero_stamps: dict[str, int] = field(default_factory=dict)
    frame_size_mismatch: int = 0
    read_errors: int = 0
    dropped: list[DroppedFrame] = field(default_factory=list)
    lost_frames: int = 0
    #: topic -> messages (not camera frames) its index declares that were never read
    missing_messages: dict[str, int] = field(default_factory=dict)
    #: channel id -> log_time of each message lost with a corrupt chunk (from its index)
    lost_log_times: dict[int, list[int]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def frames_dropped(self) -> int:
        """Camera frames lost or skipped while reading (decimation not counted)."""
        return len(self.dropped) + self.lost_frames

    def has_losses(self) -> bool:
        """Anything read was lost or skipped (what a caller must not keep quiet about)."""
        return bool(
            self.truncated
            or self.damaged
            or self.lost_messages
            or self.corrupt_chunks
            or self.corrupt_frames
            or self.corrupt_messages
            or self.read_errors
            or self.duplicate_stamps
            or self.missing_messages
            or self.frames_dropped()
        )

    def warnings(self) -> list[str]:
        """One line per problem, for the CLI."""
        out: list[str] = []
        if self.truncated:
            approx = "~" if self.lost_estimated else ""
            what = "damaged recording" if self.damaged else "truncated recording"
            out.append(
                f"{what}: read {self.recovered_messages} messages, "
                f"{approx}{self.lost_messages} lost ({self.truncation_note})"
            )
        elif self.lost_messages or self.corrupt_chunks:
            crc = f", {self.crc_errors} failing their CRC" if self.crc_errors else ""
            out.append(
                f"{self.corrupt_chunks} corrupt chunk(s){crc}: {self.lost_messages} messages lost"
            )
        if self.summary_damaged:
            out.append("the summary section fails its CRC: read by a linear scan instead")
        if self.corrupt_frames:
            out.append(f"{self.corrupt_frames} corrupt image payload(s) skipped")
        if self.corrupt_messages:
            out.append(f"{self.corrupt_messages} undecodable message(s) skipped")
        for topic, n in sorted(self.duplicate_stamps.items()):
            out.append(f"{topic}: {n} message(s) with a duplicate header stamp skipped")
        for topic, n in sorted(self.out_of_order_stamps.items()):
            out.append(f"{topic}: {n} header stamp(s) earlier than the previous one (kept)")
        for topic, n in sorted(self.zero_stamps.items()):
            out.append(f"{topic}: {n} message(s) with a zero header stamp (kept)")
        if self.frame_size_mismatch:
            out.append(f"{self.frame_size_mismatch} frame(s) differ in size from the intrinsics")
        if self.lost_frames:
            out.append(f"{self.lost_frames} camera frame(s) the container lists were never read")
        for topic, n in sorted(self.missing_messages.items()):
            out.append(f"{topic}: {n} message(s) the container lists were never read")
        if self.read_errors:
            out.append(f"reading stopped early at {self.read_errors} read error(s)")
        out.extend(self.notes)
        return out


class Source(Protocol):
    """A container reader (MCAP, ROS 1 bag, ROS 2 bag)."""

    path: Path
    kind: str  # "mcap" | "bag1" | "bag2"
    report: ReadReport

    def channels(self) -> Sequence[ChannelInfo]: ...

    def topic_stats(self) -> dict[int, tuple[int, int | None, int | None]]:
        """channel id -> (count, first log_time, last log_time)."""
        ...

    def message_count(self) -> int: ...

    def expected_count(self, channel_ids: set[int]) -> int | None:
        """How many messages of these channels the container's index or statistics declare
        (None when it has none): what a full read must account for."""
        ...

    def messages(
        self,
        channel_ids: set[int] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RawMessage]:
        """Messages in log_time order; ``[start_ns, end_ns)`` on log_time."""
        ...

    def decoder(self, channel: ChannelInfo) -> Any:
        """A callable ``bytes -> message object`` for the channel (attribute access)."""
        ...

    def metadata(self) -> dict[str, dict[str, str]]: ...

    def close(self) -> None: ...
