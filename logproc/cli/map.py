"""``logproc map``: build a map from a posed mapping recording."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from logproc.cli._options import (
    add_recipe_option,
    add_recording_options,
    add_viewer_arguments,
    name_frames_file,
    observer_from,
    read_options,
    recipe_file,
    recipe_from,
)

EXAMPLES = """\
  logproc map survey.mcap -o site_map          # poses from the recording's pose topic
  logproc map survey.bag -o site_map --poses survey_gt.tum --recipe underwater
  logproc map survey.mcap -o site_map --tf-frames map camera --rrd map.rrd
  logproc map euroc/ -o site_map --pose-topic /gt/body_pose --extrinsic body_from_cam.yaml
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="mapping recording: MCAP, ROS 1 .bag or ROS 2 bag folder")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="MAP_DIR", help="map directory")
    add_recipe_option(parser)
    add_recording_options(parser, poses=True)
    add_viewer_arguments(parser, rerun_flag=True)
    parser.add_argument(
        "--sfm",
        action="store_true",
        help="no poses: build the map by incremental SfM from the images alone (pycolmap); "
        "the map's scale and frame are then SfM's own, not metres in a world frame",
    )
    parser.add_argument("--overwrite", action="store_true", help="redo everything, ignoring caches")


def run(args: argparse.Namespace) -> int:
    from logproc.errors import MapError
    from logproc.files import check_outputs
    from logproc.io.options import extrinsic_files
    from logproc.mapping.build import build_map

    check_outputs(
        [args.recording, args.poses, args.calibration, recipe_file(args.recipe), *extrinsic_files(args)],
        files=[args.rrd],
        folders=[args.output],
        error=MapError,
    )
    observer = observer_from(args, f"map {args.recording.name}")
    try:
        with name_frames_file(args.recording):
            built = build_map(
                args.recording, args.output, recipe_from(args), read_options(args),
                overwrite=args.overwrite, quiet=args.quiet, observer=observer, sfm=args.sfm,
            )
    finally:
        if observer is not None:
            observer.close()
    if not args.quiet:
        for line in built.warnings:
            print(f"logproc: warning: {line}", file=sys.stderr)
    dropped = built.frames_dropped
    s = built.statistics
    state = "reused (same inputs and config)" if built.reused else "built"
    lost = f" ({dropped} frames dropped while reading the recording)" if dropped else ""
    print(f"map {state}: {args.output}{lost}")
    print(
        f"  frames {s.num_frames}, points {s.num_points}, mean track length {s.mean_track_length:.2f}, "
        f"mean reprojection error {s.mean_reprojection_error_px:.3f} px"
    )
    if args.sfm:
        print("  poses by SfM: scale and world frame are arbitrary (SfM's own), not metres")
    if built.frames_skipped_no_pose:
        what = "not registered by SfM" if args.sfm else "without a pose"
        print(f"  skipped {built.frames_skipped_no_pose} frames {what}", file=sys.stderr)
    return 0
