"""``logproc export REC --topic T --format tum|kitti|colmap|csv -o FILE``: poses out of a recording."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from logproc.errors import RecordingError
from logproc.files import check_outputs
from logproc.io.options import add_recording_options, extrinsic_files, open_from_args
from logproc.io.pose_files import POSE_FILE_FORMATS, write_poses

EXAMPLES = """\
  logproc export out.mcap --topic /logproc/camera_pose --format tum -o est.tum
  logproc export run.bag --tf-frames odom base_link --format csv -o odom.csv
  logproc export out.mcap --topic /logproc/camera_pose --format colmap -o images.txt
  logproc export euroc.mcap --topic /gt/body_pose --extrinsic tf:imu0 -o cam0_gt.tum
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", help="an .mcap / .bag file or a ROS 2 bag folder")
    parser.add_argument(
        "--topic",
        metavar="TOPIC",
        help="pose topic (PoseStamped, PoseWithCovarianceStamped, Odometry, Foxglove PoseInFrame, "
        "...); default: the only one. For TF use --tf-frames PARENT CHILD",
    )
    parser.add_argument("--format", choices=POSE_FILE_FORMATS, default="tum", help="file format")
    parser.add_argument(
        "--extrinsic", metavar="auto|none|tf:FRAME|FILE",
        help="export the camera's poses: the topic's composed with body_from_cam, as for "
        "`logproc map` (default: the poses as they are)",
    )
    parser.add_argument(
        "-o", "--output", type=Path, required=True, metavar="FILE", help="output file"
    )
    add_recording_options(parser, decimation=False)


def run(args: argparse.Namespace) -> int:
    check_outputs([args.recording, args.calibration, *extrinsic_files(args)], files=[args.output], error=RecordingError)
    if args.topic is not None:
        args.pose_topic = args.topic
    with open_from_args(args.recording, args) as rec:
        samples = list(rec.poses() if args.extrinsic is None else rec.camera_poses())
        warnings = rec.report().warnings()
    if not samples:
        raise RecordingError("no poses in the selected range", path=args.recording)
    write_poses(args.output, samples, args.format)
    for line in warnings:
        print(f"logproc: warning: {args.recording}: {line}", file=sys.stderr)
    if not args.quiet:
        print(f"{len(samples)} poses -> {args.output} ({args.format})", file=sys.stderr)
    return 0
