"""One entry point for every recording: :func:`open_recording` -> :class:`Recording`.

Containers: MCAP (any profile; ``cdr``, ``ros1``, ``protobuf``, ``json`` messages), ROS 1
``.bag``, ROS 2 bag folders (``.db3`` or ``.mcap`` with ``metadata.yaml``). Everything streams
in ``log_time`` order, so memory does not grow with the recording's length.

Topics are auto-detected when exactly one topic has a matching type; with several, the error
lists them and names the option to pass (a split accelerometer + gyro pair is one IMU stream).
Map poses (:meth:`Recording.camera_poses`) and IMU vectors (:meth:`Recording.cam_from_imu`) are
brought to the camera's optical frame through the extrinsics (:mod:`logproc.io.extrinsics`). The time range ``[start_ns, end_ns)`` is on
``log_time``; decimation (``every_nth``, ``max_rate_hz``) applies to camera frames only, and
``Frame.index`` counts the frames yielded after both.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

from logproc.errors import GeometryError, RecordingError
from logproc.geometry import Pose
from logproc.io.base import (
    DroppedFrame,
    RawMessage,
    Source,
)
from logproc.io.decode import (
    POSE_TYPES,
    TF_TYPES,
    CameraCache,
    CorruptMessageError,
    TfBuffer,
    decode_imu,
    decode_poses,
    image_fast_path,
    split_image,
)
from logproc.io.extrinsics import Extrinsic
from logproc.io.images import (
    MAX_IMAGE_PIXELS,
    ImageDecodeError,
    ImageTooLargeError,
    UnknownEncodingError,
)
from logproc.io.imu_merge import MergeCounts, merge_split_imu
from logproc.io.recording_topics import RecordingTopics
from logproc.records import Frame, ImuSample, PoseSample

_SQLITE_MAGIC = b"SQLite format 3\x00"
_BAG1_MAGIC = b"#ROSBAG V2.0"


@dataclass(frozen=True)
class ReadOptions:
    """What to read of a recording: topics (None = auto-detect), intrinsics, time range on
    log_time, decimation, checks; for a map, poses from a TUM file instead of a topic.

    ``strict_stamps``: out-of-order or duplicate header stamps raise instead of being counted
    (duplicates are skipped, out-of-order stamps kept, both reported by :meth:`Recording.report`).
    ``validate_crcs``: check every MCAP chunk's CRC (a chunk that fails is skipped and its
    messages counted as lost). ``max_image_pixels``: a larger frame is an error, raised
    before its pixels are allocated.

    ``extrinsic``: ``body_from_cam`` of the map poses (:meth:`Recording.camera_poses`);
    ``imu_extrinsic``: ``imu_from_cam`` (:meth:`Recording.cam_from_imu`). Both default to
    ``auto`` (``/tf_static``); see :mod:`logproc.io.extrinsics`.
    """

    camera_topic: str | None = None
    camera_info_topic: str | None = None
    calibration_file: Path | None = None
    imu_topic: str | None = None
    pose_topic: str | None = None
    tf_frames: tuple[str, str] | None = None
    pose_file: Path | None = None
    start_ns: int | None = None
    end_ns: int | None = None
    every_nth: int = 1
    max_rate_hz: float | None = None
    strict_stamps: bool = False
    validate_crcs: bool = True
    max_image_pixels: int = MAX_IMAGE_PIXELS
    extrinsic: Extrinsic = field(default_factory=Extrinsic)
    imu_extrinsic: Extrinsic = field(default_factory=Extrinsic)

    def __post_init__(self) -> None:
        if self.max_image_pixels < 1:
            raise RecordingError(f"max_image_pixels must be >= 1, got {self.max_image_pixels}")
        if self.every_nth < 1:
            raise RecordingError(f"every_nth must be >= 1, got {self.every_nth}")
        if self.max_rate_hz is not None and not self.max_rate_hz > 0:
            raise RecordingError(f"max_rate_hz must be > 0, got {self.max_rate_hz}")
        if self.start_ns is not None and self.end_ns is not None and self.end_ns <= self.start_ns:
            raise RecordingError(f"empty time range [{self.start_ns}, {self.end_ns})")

    def open(self, path: str | Path, *, with_poses: bool = True) -> Recording:
        """Open ``path`` with these options (without the pose source unless ``with_poses``)."""
        options = self if with_poses else dataclasses.replace(self, pose_topic=None, tf_frames=None)
        return open_recording(path, options)


def _open_source(path: Path, validate_crcs: bool = True) -> Source:
    from logproc.io.bag_source import BagSource
    from logproc.io.mcap_format import MAGIC
    from logproc.io.mcap_source import McapSource

    hint = "give an .mcap file, a ROS 1 .bag file or a ROS 2 bag folder (with metadata.yaml)"
    if not path.exists():
        raise RecordingError("no such file or folder", path=path, hint=hint)
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return BagSource(path, "bag2")
        inside = sorted(p.name for p in path.iterdir() if p.suffix in (".mcap", ".bag", ".db3"))
        extra = f"; it holds {', '.join(inside[:5])}" if inside else ""
        raise RecordingError(
            f"folder is not a ROS 2 bag (no metadata.yaml){extra}", path=path, hint=hint
        )
    if path.name == "metadata.yaml":
        return BagSource(path.parent, "bag2")
    if not path.is_file():
        kind = "a FIFO" if path.is_fifo() else "a device" if path.is_char_device() or path.is_block_device() else "a socket" if path.is_socket() else "a special file"
        raise RecordingError(f"not a regular file ({kind}): a recording must be a file or a bag folder", path=path, hint=hint)
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except OSError as err:
        raise RecordingError(f"cannot read: {err.strerror}", path=path) from err
    if head[:8] == MAGIC:
        return McapSource(path, validate_crcs=validate_crcs)
    if head.startswith(_BAG1_MAGIC):
        return BagSource(path, "bag1")
    if head.startswith(_SQLITE_MAGIC):
        if (path.parent / "metadata.yaml").is_file():
            return BagSource(path.parent, "bag2")
        if path.suffix != ".db3":
            raise RecordingError(
                "an SQLite file that is not a ROS 2 .db3 bag", path=path, hint=hint
            )
        return BagSource(path, "bag2")  # rosbags reads a lone .db3 too
    if not head:
        raise RecordingError("empty file (0 bytes), not a recording", path=path, hint=hint)
    raise RecordingError("not a recording (unknown file format)", path=path, hint=hint)


def open_recording(path: str | Path, options: ReadOptions | None = None, **fields: Any) -> Recording:
    """Open a recording with ``options`` (or the :class:`ReadOptions` ``fields`` given as
    keywords). Raises RecordingError (one line, naming the file) when it cannot."""
    try:
        options = dataclasses.replace(options or ReadOptions(), **fields)
    except RecordingError as err:
        raise RecordingError(err.message, path=path) from err
    except TypeError as err:
        raise TypeError(f"open_recording: {err}") from err
    if options.calibration_file is not None:
        options = dataclasses.replace(options, calibration_file=Path(options.calibration_file))
    source = _open_source(Path(path), options.validate_crcs)
    try:
        return Recording(source, options)
    except BaseException:
        source.close()
        raise


class StampCheck:
    """Counts duplicate and out-of-order header stamps of one stream into the recording's
    read report (raises under ``strict_stamps``)."""

    def __init__(self, recording: Recording, topic: str, what: str) -> None:
        self.rec = recording
        self.topic = topic
        self.what = what
        self.last: int | None = None

    def keep(self, stamp_ns: int) -> bool:
        """False for a duplicate (skip it); out-of-order stamps are counted and kept."""
        report = self.rec._report
        last = self.last
        if last is not None and stamp_ns == last:
            if self.rec.options.strict_stamps:
                raise RecordingError(
                    f"{self.topic}: duplicate header stamp {stamp_ns} ns",
                    path=self.rec.path,
                    hint="drop strict_stamps / --strict-stamps to skip duplicates",
                )
            report.duplicate_stamps[self.topic] = report.duplicate_stamps.get(self.topic, 0) + 1
            return False
        if last is not None and stamp_ns < last:
            if self.rec.options.strict_stamps:
                raise RecordingError(
                    f"{self.topic}: header stamp {stamp_ns} ns is earlier than the previous "
                    f"{self.what} ({last} ns)",
                    path=self.rec.path,
                    hint="drop strict_stamps / --strict-stamps to read it in log_time order",
                )
            report.out_of_order_stamps[self.topic] = (
                report.out_of_order_stamps.get(self.topic, 0) + 1
            )
            return True
        self.last = stamp_ns
        return True


class Recording(RecordingTopics):
    """An open recording (context manager). See :func:`open_recording`. Topics, their
    detection, intrinsics and raw messages: :class:`RecordingTopics`; here the decoded streams."""

    # -- plumbing ---------------------------------------------------------------------------

    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        self._source.close()

    # -- streams ----------------------------------------------------------------------------

    def frames(self) -> Iterator[Frame]:
        """Decoded frames in log_time order; corrupt payloads skipped and counted.

        ``Frame.camera`` is the calibration file's camera, or the latest camera-info message
        (the first one for frames before it).
        """
        topic = self.camera_topic()
        o = self.options
        use_topic_info = o.calibration_file is None and self._detected.camera_info is not None
        camera = self._camera_or_none()
        info_topic = self._detected.camera_info
        topics = [topic] + ([info_topic] if use_topic_info and info_topic else [])
        check = StampCheck(self, topic, "frame")
        min_gap_ns = None if o.max_rate_hz is None else round(1e9 / o.max_rate_hz)
        last_kept: int | None = None
        cameras = CameraCache()
        seen = 0
        index = 0
        camera_messages = 0
        corrupt_before = self._report.corrupt_frames
        report = self._report
        decoders: dict[int, Callable[[bytes], Any]] = {}
        for msg in self._messages(topics):
            channel = msg.channel
            decoder = decoders.get(channel.id)
            if decoder is None:
                # The sliced CompressedImage needs no generic decoder: skip building one.
                fast = channel.topic == topic and image_fast_path(channel) is not None
                decoder = _no_decoder if fast else self._decoder(channel)
                decoders[channel.id] = decoder
            if channel.topic != topic:
                try:
                    cam = cameras.decode(channel, msg.data, decoder)
                except (CorruptMessageError, GeometryError):
                    self._report.corrupt_messages += 1
                    continue
                if cam is not None:
                    camera = cam
                continue
            camera_messages += 1
            try:
                stamp, frame_id, pixels = split_image(
                    channel, msg.data, decoder, max_pixels=o.max_image_pixels
                )
            except CorruptMessageError as err:
                report.corrupt_frames += 1
                self._drop(None, msg.log_time_ns, f"corrupt image message: {err}")
                continue
            if stamp == 0:
                report.zero_stamps[topic] = report.zero_stamps.get(topic, 0) + 1
            if not check.keep(stamp):
                self._drop(stamp, msg.log_time_ns, "duplicate header stamp")
                continue
            seen += 1
            if (seen - 1) % o.every_nth:
                self._report.decimated_frames += 1
                continue
            # 1 ms slack: recorders jitter, a 10 Hz stream must survive max_rate_hz=10.
            if (
                min_gap_ns is not None
                and last_kept is not None
                and stamp - last_kept < min_gap_ns - 1_000_000
            ):
                self._report.decimated_frames += 1
                continue
            try:
                image = pixels()
            except UnknownEncodingError as err:
                raise RecordingError(f"{topic}: {err}", path=self.path) from err
            except ImageTooLargeError as err:
                raise RecordingError(
                    f"{topic}: the frame logged at {msg.log_time_ns} ns: {err}",
                    path=self.path,
                    hint="raise the limit with --max-image-pixels N (max_image_pixels=N)",
                ) from err
            except ImageDecodeError as err:
                report.corrupt_frames += 1
                self._drop(stamp, msg.log_time_ns, f"corrupt image payload: {err}")
                continue
            last_kept = stamp
            if camera is not None and (camera.width, camera.height) != (
                image.shape[1],
                image.shape[0],
            ):
                self._report.frame_size_mismatch += 1
            yield Frame(
                index=index,
                stamp_ns=stamp,
                log_time_ns=msg.log_time_ns,
                topic=topic,
                frame_id=frame_id,
                image=image,
                camera=camera,
            )
            index += 1
        self._account(topic, camera_messages)
        if index == 0:
            corrupt = report.corrupt_frames - corrupt_before
            if corrupt and corrupt == camera_messages:
                raise RecordingError(f"{topic}: all {corrupt} frames are corrupt", path=self.path)
            if report.has_losses():
                why = "; ".join(report.warnings()[:3])
                raise RecordingError(f"{topic}: no frame could be read ({why})", path=self.path)
            where = " in the selected time range" if o.start_ns or o.end_ns else ""
            raise RecordingError(f"{topic}: no frames{where}", path=self.path)

    def _drop(self, stamp_ns: int | None, log_time_ns: int | None, reason: str) -> None:
        key = (stamp_ns, log_time_ns, reason)
        if key not in self._dropped_keys:  # a second pass over the frames meets it again
            self._dropped_keys.add(key)
            self._report.dropped.append(DroppedFrame(stamp_ns, log_time_ns, reason))

    def _check_count(self, topic: str, seen: int) -> None:
        """After a full pass over a topic: messages its index declares that were never read
        (and not already counted with a corrupt chunk) become a counted loss."""
        o = self.options
        if o.start_ns is not None or o.end_ns is not None:
            return
        ids = {c.id for c in self._topic_channels(topic)}
        expected = self._source.expected_count(ids)
        if expected is None:
            return
        in_chunks = sum(len(self._report.lost_log_times.get(cid, ())) for cid in ids)
        missing = expected - seen - in_chunks
        if missing > 0:
            known = self._report.missing_messages.get(topic, 0)
            self._report.missing_messages[topic] = max(known, missing)

    def _account(self, topic: str, camera_messages: int) -> None:
        """After a full pass: frames lost with corrupt chunks, and any shortfall against what
        the container's index declares, become counted losses."""
        o = self.options
        ids = {c.id for c in self._topic_channels(topic)}
        lo = -1 if o.start_ns is None else o.start_ns
        hi = 1 << 64 if o.end_ns is None else o.end_ns
        lost = sorted(
            t for cid in ids for t in self._report.lost_log_times.get(cid, ()) if lo <= t < hi
        )
        for t in lost:
            self._drop(None, t, "lost with a corrupt chunk")
        if o.start_ns is None and o.end_ns is None:
            expected = self._source.expected_count(ids)
            if expected is not None:
                missing = expected - camera_messages - len(lost)
                self._report.lost_frames = max(self._report.lost_frames, missing)

    def imu(self) -> Iterator[ImuSample]:
        """IMU samples in log_time order (duplicate stamps skipped, counted)."""
        d = self._detected
        topic = self._need("IMU", "imu_topic= / --imu-topic", d.imu, d.imu_candidates)
        if d.imu_accel is not None:
            yield from self._merged_imu(d.imu_accel, topic)
            return
        check = StampCheck(self, topic, "sample")
        seen = {topic: 0}
        for _, sample in self._decoded_imu([topic], seen):
            if check.keep(sample.stamp_ns):
                yield sample
        self._check_count(topic, seen[topic])

    def _decoded_imu(self, topics: list[str], seen: dict[str, int]) -> Iterator[tuple[str, ImuSample]]:
        """(topic, sample) of the IMU ``topics`` in log_time order; undecodable ones counted,
        every message counted per topic in ``seen``."""
        for msg in self._messages(topics):
            seen[msg.channel.topic] += 1
            try:
                sample = decode_imu(msg.channel, msg.data, self._decoder(msg.channel), msg.log_time_ns)
            except (CorruptMessageError, AttributeError):
                self._report.corrupt_messages += 1
                continue
            yield msg.channel.topic, sample

    def _merged_imu(self, accel_topic: str, gyro_topic: str) -> Iterator[ImuSample]:
        """One IMU stream from a split accelerometer + gyro pair (see :mod:`logproc.io.imu_merge`)."""
        check = StampCheck(self, gyro_topic, "sample")
        seen = {accel_topic: 0, gyro_topic: 0}
        counts = MergeCounts()

        def tagged() -> Iterator[tuple[str, ImuSample]]:
            for topic, sample in self._decoded_imu([accel_topic, gyro_topic], seen):
                if topic == accel_topic:
                    yield "accel", sample
                elif check.keep(sample.stamp_ns):
                    yield "gyro", sample

        yield from merge_split_imu(tagged(), counts)
        for topic, n in seen.items():
            self._check_count(topic, n)
        if counts.dropped_gyro:
            self._note(
                f"{gyro_topic}: {counts.dropped_gyro} gyro sample(s) with no {accel_topic} "
                "sample within 50 ms dropped (nothing to interpolate the acceleration from)"
            )

    def cam_from_imu(self) -> Pose:
        """The IMU's axes in the camera's (``cam_from_imu``; its rotation turns IMU vectors into
        the camera frame): from ``imu_extrinsic`` (a file: ``imu_from_cam``), else (``auto``)
        ``/tf_static`` between the IMU messages' frame and the camera frame. Identity when
        ``none``, when the frames are the same or unnamed, or when nothing links them (then
        with a warning in the read report)."""
        return self._imu_axes()[0]

    def imu_axes_known(self) -> bool:
        """Whether :meth:`cam_from_imu` is known rather than assumed: given (``imu_extrinsic``
        a file, a TF frame or ``none``), the same frame as the camera's, or linked by
        ``/tf_static``; not when a frame is unnamed or nothing links them."""
        return self._imu_axes()[1]

    def _imu_axes(self) -> tuple[Pose, bool]:
        spec = self.options.imu_extrinsic
        if spec.mode == "none":
            return Pose.identity(), True
        if spec.mode == "file":
            assert spec.body_from_cam is not None
            return spec.body_from_cam.inverse(), True
        if spec.mode == "tf":
            return self._tf_extrinsic(str(spec.frame), "imu extrinsic", "pass --imu-extrinsic FILE (imu_from_cam)").inverse(), True
        cam = self.camera_frame_id()
        imu_frame = self.imu_frame_id()
        if not cam or not imu_frame:
            return Pose.identity(), False
        if imu_frame == cam:
            return Pose.identity(), True
        imu_from_cam = self.static_tf().lookup(imu_frame, cam)
        if imu_from_cam is not None:
            return imu_from_cam.inverse(), True
        self._note(
            f"IMU frame {imu_frame} is not the camera frame {cam} and no /tf_static transform "
            "links them: the IMU axes are taken as the camera's (pass --imu-extrinsic FILE "
            "with imu_from_cam, or --imu-extrinsic none to keep them so quietly)"
        )
        return Pose.identity(), False

    def imu_frame_id(self) -> str:
        """The IMU messages' ``header.frame_id`` (the gyro's for a split IMU; "" when unknown)."""
        d = self._detected
        if d.imu is None:
            return ""
        for msg in self._source.messages({c.id for c in self._topic_channels(d.imu)}):
            try:
                return decode_imu(msg.channel, msg.data, self._decoder(msg.channel), msg.log_time_ns).frame_id
            except (CorruptMessageError, AttributeError):
                continue
        return ""

    def _tf_extrinsic(self, frame: str, what: str, fix: str) -> Pose:
        """``frame_from_cam`` through ``/tf_static`` for an extrinsic given as ``tf:FRAME``;
        RecordingError (``what`` names the option, ``fix`` the way out) when the images name no
        camera frame or no static transform links the two."""
        cam = self.camera_frame_id()
        if not cam:
            raise RecordingError(f"{what} tf:{frame}: the images name no camera frame", path=self.path, hint=fix)
        found = self.static_tf().lookup(frame, cam)
        if found is None:
            frames = ", ".join(sorted(self.static_tf().frames())[:20]) or "none"
            raise RecordingError(
                f"{what} tf:{frame}: no /tf_static transform {frame} -> {cam} (frames: {frames})",
                path=self.path, hint=fix,
            )
        return found

    def camera_poses(self) -> Iterator[PoseSample]:
        """Map poses as ``world_from_cam`` of the camera's optical frame: the pose file
        (``pose_file``, TUM) or :meth:`poses`, composed with the ``extrinsic``:
        ``world_from_cam = world_from_body @ body_from_cam``.

        ``auto`` (default): poses of a named frame (Odometry's / TF's child) other than the
        camera's go through the ``/tf_static`` chain from it to the camera frame; when none
        links them, or when poses that name no frame look like a body's (the camera is mounted
        on another frame in ``/tf_static``, or the topic's name says body / imu / base), they
        are taken as the camera's and the read report warns how to fix it.
        """
        o = self.options
        samples: Iterable[PoseSample]
        if o.pose_file is not None:
            from logproc.io.pose_files import read_tum

            samples, label, from_file = read_tum(o.pose_file), str(o.pose_file), True
        else:
            if o.tf_frames is not None:
                label = f"TF {o.tf_frames[0]} -> {o.tf_frames[1]}"
            else:
                label = self._pose_topic()
            samples, from_file = self.poses(), False
        body_from_cam: Pose | None = None
        cam = ""
        first = True
        for s in samples:
            if first:
                first = False
                body_from_cam = self._pose_extrinsic(s, label, from_file)
                cam = self.camera_frame_id() if body_from_cam is not None else ""
            if body_from_cam is None:
                yield s
            else:
                yield PoseSample(
                    s.stamp_ns, s.log_time_ns, s.frame_id, cam or s.child_frame_id,
                    s.parent_from_child @ body_from_cam,
                )

    def _pose_extrinsic(self, sample: PoseSample, label: str, from_file: bool) -> Pose | None:
        """``body_from_cam`` for the map poses (None: they are the camera's)."""
        spec = self.options.extrinsic
        if spec.mode == "none":
            return None
        if spec.mode == "file":
            return spec.body_from_cam
        if spec.mode == "tf":
            return self._tf_extrinsic(str(spec.frame), "extrinsic", "pass --extrinsic FILE (body_from_cam)")
        cam = self.camera_frame_id()
        if from_file:
            return None  # a TUM file holds world_from_cam (its frame names are the reader's)
        fix = "pass --extrinsic FILE (body_from_cam, see the README), or --extrinsic none if they are the camera's"
        body = sample.child_frame_id
        if body:
            if not cam or body == cam:
                return None
            found = self.static_tf().lookup(body, cam)
            if found is not None:
                return found
            self._note(
                f"{label}: the poses are of frame {body}, not of the camera frame {cam}, and "
                f"no /tf_static transform links them: taken as the camera's; {fix}"
            )
            return None
        if not cam:
            return None  # without a camera frame name there is nothing to compare
        mounted = self.static_tf().ancestors(cam)
        if mounted:
            root = mounted[-1]
            self._note(
                f"{label}: the poses name no frame of their own and /tf_static mounts the camera "
                f"frame {cam} on {root}: taken as the camera's; if they are {root}'s, pass "
                f"--extrinsic tf:{root}; else {fix}"
            )
        elif _words(label) & _BODY_WORDS:
            self._note(
                f"{label}: the poses name no frame of their own and the topic's name says they "
                f"are a body's, not the camera frame {cam}'s: taken as the camera's; {fix}"
            )
        return None

    def _pose_topic(self) -> str:
        """The pose topic: the one asked for, else the only one (RecordingError otherwise)."""
        o = self.options
        if o.pose_topic is not None:
            return o.pose_topic
        cands = self._detected.poses
        hint_tf = "; for a TF pair pass tf_frames=(parent, child) / --tf-frames PARENT CHILD"
        if not cands:
            raise RecordingError(
                "no pose topic in the recording"
                + (f" (TF topics: {', '.join(self._detected.tf)})" if self._detected.tf else ""),
                path=self.path,
                hint="pose types: " + ", ".join(POSE_TYPES) + hint_tf,
            )
        if len(cands) > 1:
            raise RecordingError(
                f"several pose topics: {', '.join(cands)}",
                path=self.path,
                hint="choose one with pose_topic= / --pose-topic" + hint_tf,
            )
        return cands[0]

    def poses(self) -> Iterator[PoseSample]:
        """Pose samples of the pose topic, or of the ``tf_frames`` pair through the TF tree.

        With ``tf_frames=(parent, child)``: ``parent_from_child`` each time a transform on the
        chain between them changes (static transforms included).
        """
        o = self.options
        if o.tf_frames is not None:
            yield from self._tf_poses(*o.tf_frames)
            return
        topic = self._pose_topic()
        chans = self._topic_channels(topic)
        if chans and chans[0].msgtype in TF_TYPES:
            frames = sorted(self._tf_frame_names([topic]))
            raise RecordingError(
                f"{topic} is a TF topic: name the transform",
                path=self.path,
                hint=f"pass tf_frames=(parent, child) / --tf-frames PARENT CHILD; frames: {', '.join(frames[:12])}",
            )
        check = StampCheck(self, topic, "pose")
        seen = 0
        for msg in self._messages([topic]):
            seen += 1
            try:
                samples = decode_poses(
                    msg.channel, msg.data, self._decoder(msg.channel), msg.log_time_ns
                )
            except (CorruptMessageError, AttributeError):
                self._report.corrupt_messages += 1
                continue
            for sample in samples:
                if check.keep(sample.stamp_ns):
                    yield sample
        self._check_count(topic, seen)

    def _tf_frame_names(self, topics: Iterable[str], limit: int = 200) -> set[str]:
        names: set[str] = set()
        ids = {c.id for t in topics for c in self._topic_channels(t)}
        for k, msg in enumerate(self._source.messages(ids)):
            if k >= limit:
                break
            try:
                for s in decode_poses(
                    msg.channel, msg.data, self._decoder(msg.channel), msg.log_time_ns
                ):
                    names.update((s.frame_id, s.child_frame_id))
            except (CorruptMessageError, AttributeError):
                continue
        return names

    def _tf_poses(self, parent: str, child: str) -> Iterator[PoseSample]:
        tf_topics = self._detected.tf
        if self.options.pose_topic is not None:
            tf_topics = [self.options.pose_topic] + [t for t in tf_topics if "static" in t]
        if not tf_topics:
            raise RecordingError("no TF topic in the recording", path=self.path)
        static_topics = [t for t in tf_topics if "static" in t]
        dynamic_topics = [t for t in tf_topics if t not in static_topics]
        buffer = TfBuffer()
        # Static transforms hold at every time: load them before the dynamic stream.
        static_ids = {c.id for t in static_topics for c in self._topic_channels(t)}
        last_static: PoseSample | None = None
        for msg in self._source.messages(static_ids) if static_ids else iter(()):
            for s in self._decode_tf(msg):
                buffer.add(s)
                last_static = s
        check = StampCheck(self, f"{parent}->{child}", "transform")
        emitted = 0
        for msg in self._messages(dynamic_topics):
            for s in self._decode_tf(msg):
                buffer.add(s)
                edges = buffer.path_edges(parent, child)
                if edges is None or s.child_frame_id not in edges:
                    continue
                pose = buffer.lookup(parent, child)
                if pose is None or not check.keep(s.stamp_ns):
                    continue
                emitted += 1
                yield PoseSample(s.stamp_ns, msg.log_time_ns, parent, child, pose)
        if emitted == 0:
            pose = buffer.lookup(parent, child)
            if pose is not None and last_static is not None:
                yield PoseSample(last_static.stamp_ns, last_static.log_time_ns, parent, child, pose)
                return
            frames = ", ".join(sorted(buffer.frames())[:20]) or "none"
            raise RecordingError(
                f"no transform {parent} -> {child} in {', '.join(tf_topics)} (frames: {frames})",
                path=self.path,
            )

    def _decode_tf(self, msg: RawMessage) -> list[PoseSample]:
        try:
            return decode_poses(msg.channel, msg.data, self._decoder(msg.channel), msg.log_time_ns)
        except (CorruptMessageError, AttributeError):
            self._report.corrupt_messages += 1
            return []


#: words of a pose topic's name that say its poses are a body's, not a camera's
_BODY_WORDS = frozenset({"body", "imu", "base", "vehicle", "robot"})


def _words(name: str) -> set[str]:
    return {w for w in name.lower().replace("-", "_").replace("/", "_").split("_") if w}


def _no_decoder(data: bytes) -> Any:
    raise AssertionError("the fast path decodes this message")
