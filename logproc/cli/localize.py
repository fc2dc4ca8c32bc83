"""``logproc localize``: localize every frame of a mission against a map."""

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
  logproc localize mission.mcap --map site_map -o localized.mcap
  logproc localize mission.mcap --map site_map -o localized.mcap --copy-input --rrd run.rrd
  logproc localize mission.bag --map site_map -o out.mcap --recipe underwater --every-nth 2
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", type=Path, help="mission recording: MCAP, ROS 1 .bag or ROS 2 bag folder")
    parser.add_argument("--map", type=Path, required=True, metavar="MAP_DIR", help="map built by `logproc map`")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.mcap", help="output MCAP")
    add_recipe_option(parser)
    add_recording_options(parser)
    add_viewer_arguments(parser, rerun_flag=True)
    parser.add_argument("--copy-input", action="store_true", help="copy every input channel into the output")
    parser.add_argument(
        "--annotate", action="store_true",
        help="also write each frame's keypoints, inliers and matched map points (for `logproc view`)",
    )
    parser.add_argument("--cache-dir", type=Path, help="caches (default: OUT.mcap.cache beside the output)")
    parser.add_argument("--overwrite", action="store_true", help="redo everything, ignoring caches")


def run(args: argparse.Namespace) -> int:
    from logproc.errors import LocalizationError
    from logproc.files import check_outputs
    from logproc.io.options import extrinsic_files
    from logproc.localization.run import localize

    check_outputs(
        [args.mission, args.map, args.calibration, recipe_file(args.recipe), *extrinsic_files(args)],
        files=[args.output, args.rrd],
        folders=[args.cache_dir or args.output.with_name(args.output.name + ".cache")],
        error=LocalizationError,
    )
    observer = observer_from(args, f"localize {args.mission.name}")
    try:
        with name_frames_file(args.mission):
            loc = localize(
                args.mission, args.map, args.output, recipe_from(args), read_options(args),
                copy_input=args.copy_input, annotate=args.annotate, cache_dir=args.cache_dir, overwrite=args.overwrite,
                quiet=args.quiet, observer=observer,
            )
    finally:
        if observer is not None:
            observer.close()
    print_summary(loc, quiet=args.quiet)
    return 0


def print_summary(loc: object, *, quiet: bool = False) -> None:
    """The warnings (unless ``quiet``), then the result line (frames the reader dropped count
    as not localized)."""
    from logproc.localization.run import Localization

    assert isinstance(loc, Localization)
    if not quiet:
        for line in loc.warnings:
            print(f"logproc: warning: {line}", file=sys.stderr)
    n = max(1, loc.num_frames)
    counts = ", ".join(f"{k} {v}" for k, v in loc.counts.items())
    if loc.dropped:
        counts += f"; dropped while reading {loc.dropped}"
    unread_listed = sum(r.stage == "read" for r in loc.results)
    total = loc.num_frames + loc.dropped - unread_listed
    print(f"localized {loc.num_frames - loc.counts.get('failed', 0)}/{total} frames ({counts}) -> {loc.output}")
    stages = ", ".join(f"{k} {v / n:.3f}" for k, v in loc.timings_s.items())
    print(f"  seconds per frame: {stages}; total {sum(loc.timings_s.values()) / n:.3f}")
