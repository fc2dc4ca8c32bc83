"""``logproc view``: show result files in Rerun (or save them as an .rrd)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from logproc.errors import VizError
from logproc.files import check_outputs

EXAMPLES = """\
  logproc view out.mcap --map map_dir --gt query_gt.tum --imu-from mission.mcap --rrd out.rrd
  logproc view out.mcap --map map_dir --imu-from mission.mcap --spawn --memory-limit 2GB
  logproc view out.mcap --connect 192.168.1.20:9876 --image-every 5
"""


def configure(parser: argparse.ArgumentParser) -> None:
    from logproc.viz.options import add_viewer_arguments

    parser.add_argument("results", metavar="OUT.mcap", help="output MCAP of `logproc localize`/`run`")
    parser.add_argument("--map", dest="map_dir", metavar="MAP_DIR", help="map directory to show")
    parser.add_argument("--gt", metavar="GT", help="ground-truth camera poses (TUM, world_from_cam)")
    parser.add_argument(
        "--imu-from", metavar="REC", help="recording whose IMU to plot (usually the mission)"
    )
    parser.add_argument(
        "--images-from",
        metavar="REC",
        help="recording with the mission images (default: the --imu-from recording, then OUT.mcap)",
    )
    add_viewer_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from logproc.viz.from_files import build_recording
    from logproc.viz.options import logger_from_args

    results = Path(args.results)
    if not results.is_file():
        raise VizError("no such file", path=results, hint="give the output MCAP of `logproc localize`")
    for name in ("map_dir", "gt", "imu_from", "images_from"):
        value = getattr(args, name)
        if value is not None and not Path(value).exists():
            raise VizError("no such file or directory", path=value)
    check_outputs(
        [results, args.map_dir, args.gt, args.imu_from, args.images_from], files=[args.rrd], error=VizError
    )
    logger = logger_from_args(args, recording_name=results.name)
    if logger is None:
        raise VizError(
            "nothing to show the recording in", hint="add --rrd FILE, --spawn or --connect ADDR"
        )
    try:
        counts = build_recording(
            logger,
            results,
            map_dir=args.map_dir,
            gt_path=args.gt,
            imu_from=args.imu_from,
            images_from=args.images_from,
            quiet=args.quiet,
        )
    except BaseException:
        logger.abort()
        raise
    logger.close()
    if not args.quiet:
        where = f" -> {args.rrd}" if args.rrd else ""
        print(
            f"view: {counts.results} results ({counts.frames_with_image} with image, "
            f"{counts.annotated} with keypoints/matches), "
            f"{counts.map_points} map points, {counts.map_cameras} map cameras, "
            f"{counts.gt_poses} GT poses, {counts.imu_samples} IMU samples{where}",
            file=sys.stderr,
        )
    return 0
