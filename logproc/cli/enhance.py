"""``logproc enhance REC -o OUT.mcap --model ENHANCER.pt | --method clahe|grayworld|blur|none``.

Writes an MCAP with every input channel copied through unchanged and the enhanced images as a
new image channel beside the originals (default: the camera topic without ``/compressed``,
plus ``/enhanced``, e.g. ``/camera/image/enhanced``), so both can be compared in a viewer.
"""

from __future__ import annotations

import argparse
import heapq
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

EXAMPLES = """\
  logproc enhance mission.mcap -o enhanced.mcap --model enhancer.pt
  logproc enhance mission.mcap -o clahe.mcap --method clahe   # or grayworld, blur
"""


def configure(parser: argparse.ArgumentParser) -> None:
    from logproc.io.options import add_recording_options

    parser.add_argument("recording", help="an .mcap / .bag file or a ROS 2 bag folder")
    parser.add_argument(
        "-o", "--output", type=Path, required=True, metavar="OUT.mcap", help="output MCAP"
    )
    how = parser.add_mutually_exclusive_group(required=True)
    how.add_argument("--model", type=Path, metavar="ENHANCER.pt", help="a trained enhancer")
    how.add_argument(
        "--method",
        choices=("clahe", "grayworld", "blur", "none"),
        help="a classical method instead (blur: a 1 px Gaussian)",
    )
    parser.add_argument(
        "--output-topic",
        metavar="TOPIC",
        help="topic of the enhanced images (default: CAMERA_TOPIC without /compressed + /enhanced)",
    )
    parser.add_argument(
        "--no-copy", action="store_true", help="write only the enhanced channel (no copy-through)"
    )
    parser.add_argument("--jpeg-quality", type=int, default=95, help="JPEG quality (default 95)")
    parser.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda")
    add_recording_options(parser)


def enhanced_topic(camera_topic: str) -> str:
    """``/camera/image/compressed`` -> ``/camera/image/enhanced``; ``/cam0/image_raw`` ->
    ``/cam0/image_raw/enhanced``."""
    base = camera_topic.removesuffix("/compressed").rstrip("/")
    return f"{base}/enhanced"


def run(args: argparse.Namespace) -> int:
    from logproc.errors import EnhanceError
    from logproc.files import check_outputs
    from logproc.frontend.config import EnhanceConfig, EnhanceMethod
    from logproc.frontend.enhance.apply import enhance_frames, make_enhancer
    from logproc.io.container_writer import RecordingFormat
    from logproc.io.options import open_from_args
    from logproc.io.writer import RecordingWriter, mcap_profile
    from logproc.progress import Progress
    from logproc.provenance import versions

    check_outputs(
        [args.recording, args.model, args.calibration], files=[args.output], error=EnhanceError
    )
    method = "learned" if args.model is not None else args.method
    enhancer = make_enhancer(
        EnhanceConfig(
            method=cast(EnhanceMethod, method),
            model="" if args.model is None else str(args.model),
            device=args.device,
        )
    )
    with (
        open_from_args(args.recording, args) as frames_rec,
        open_from_args(args.recording, args) as copy_rec,
    ):
        camera_topic = frames_rec.camera_topic()
        topic = args.output_topic or enhanced_topic(camera_topic)
        if not args.no_copy and any(t.name == topic for t in copy_rec.topics()):
            raise EnhanceError(
                f"the recording has a topic {topic} already",
                path=args.recording,
                hint="choose another --output-topic",
            )
        total = next((t.count for t in frames_rec.topics() if t.name == camera_topic), None)
        encoding = frames_rec.first_message(camera_topic)
        protobuf = encoding is not None and encoding.channel.message_encoding == "protobuf"
        fmt: RecordingFormat = "mcap-protobuf" if protobuf else "mcap-ros2"
        meta = {"method": method, **enhancer.describe(), **versions()}
        frames = enhance_frames(frames_rec.frames(), enhancer)
        written = 0
        encodings = {"protobuf" if protobuf else "cdr"} | (
            set() if args.no_copy else {"cdr" if t.encoding == "ros1" else t.encoding for t in copy_rec.topics()}
        )
        with RecordingWriter(
            args.output, fmt, profile_metadata={"role": "enhanced"}, profile=mcap_profile(encodings)
        ) as w:
            w.write_metadata("logproc.enhance", {k: str(v) for k, v in meta.items()})
            copy = iter(()) if args.no_copy else _copy_stream(copy_rec)
            with Progress("enhance", total=total, quiet=args.quiet) as progress:
                for kind, item in _merge(frames, copy):
                    if kind == "frame":
                        w.write_image(
                            topic,
                            item.stamp_ns,
                            item.log_time_ns,
                            item.image,
                            item.frame_id,
                            encoding="jpeg",
                            jpeg_quality=args.jpeg_quality,
                        )
                        written += 1
                        progress.advance()
                    else:
                        w.write_raw(item.topic, **item.kwargs)
        warnings = frames_rec.report().warnings()
    for line in warnings:
        print(f"logproc: warning: {args.recording}: {line}", file=sys.stderr)
    if not args.quiet:
        print(f"{written} enhanced frames ({method}) on {topic} -> {args.output}", file=sys.stderr)
    return 0


class _Raw:
    """A message ready for ``RecordingWriter.write_raw`` (ROS 1 channels converted to ROS 2)."""

    __slots__ = ("kwargs", "log_time_ns", "topic")

    def __init__(self, topic: str, log_time_ns: int, kwargs: dict[str, Any]) -> None:
        self.topic = topic
        self.log_time_ns = log_time_ns
        self.kwargs = kwargs


def _copy_stream(rec: Any) -> Iterator[_Raw]:
    converters: dict[int, Any] = {}
    for msg in rec.raw_messages():
        ch = msg.channel
        schema = (ch.schema_name, ch.schema_encoding, ch.schema_data)
        encoding, data = ch.message_encoding, msg.data
        if encoding == "ros1":
            # The output is ROS 2 MCAP: ROS 1 channels are copied through as cdr.
            from logproc.io.results import Ros1ToRos2

            conv = converters.get(ch.id)
            if conv is None:
                conv = converters[ch.id] = Ros1ToRos2(rec, ch)
            schema = (conv.msgtype, "ros2msg", conv.schema)
            encoding, data = "cdr", bytes(conv.convert(data))
        yield _Raw(
            ch.topic,
            msg.log_time_ns,
            {
                "schema_name": schema[0],
                "schema_encoding": schema[1],
                "schema_data": schema[2],
                "message_encoding": encoding,
                "data": data,
                "log_time_ns": msg.log_time_ns,
                "publish_time_ns": msg.publish_time_ns,
                "sequence": msg.sequence,
                "channel_metadata": ch.metadata,
            },
        )


def _merge(frames: Iterator[Any], copy: Iterator[_Raw]) -> Iterator[tuple[str, Any]]:
    """Both streams in log_time order; at equal times the original comes first."""
    tagged_copy = ((m.log_time_ns, 0, i, "raw", m) for i, m in enumerate(copy))
    tagged_frames = ((f.log_time_ns, 1, i, "frame", f) for i, f in enumerate(frames))
    for _, _, _, kind, item in heapq.merge(tagged_copy, tagged_frames):
        yield kind, item
