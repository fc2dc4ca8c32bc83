"""``logproc run``: map -> localize -> eval (-> viewer) in one command."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from logproc.cli._options import (
    add_recipe_option,
    add_viewer_arguments,
    observer_from,
    recipe_file,
)
from logproc.errors import RecipeError
from logproc.files import check_outputs
from logproc.io.options import add_extrinsic_options, extrinsic_files, extrinsics_from

EXAMPLES = """\
  logproc run underwater --map-recording survey.mcap --mission mission.mcap --gt mission_gt.tum -o run/
  logproc run my_recipe.toml                   # inputs from the recipe's [run] table
"""


def configure(parser: argparse.ArgumentParser) -> None:
    add_recipe_option(parser)
    parser.add_argument("recipe_file", nargs="?", help="recipe name or TOML file (same as --recipe)")
    parser.add_argument("--map-recording", type=Path, help="posed mapping recording (or [run] map_recording)")
    parser.add_argument("--mission", type=Path, help="mission recording (or [run] mission_recording)")
    parser.add_argument("--gt", type=Path, help="mission ground truth: TUM file or recording (or [run] ground_truth)")
    parser.add_argument("--poses", type=Path, metavar="FILE.tum", help="map poses from a TUM file instead of a topic")
    add_extrinsic_options(parser)
    parser.add_argument("-o", "--work-dir", type=Path, help="output folder (or [run] work_dir; default: run-<recipe>)")
    parser.add_argument("--copy-input", action="store_true", help="copy every input channel into the output")
    parser.add_argument("--annotate", action="store_true", help="also write keypoints, inliers and matches")
    parser.add_argument("--overwrite", action="store_true", help="redo everything, ignoring caches")
    add_viewer_arguments(parser, rerun_flag=True)


def run(args: argparse.Namespace) -> int:
    from logproc.io.recording import ReadOptions
    from logproc.localization.run import localize
    from logproc.mapping.build import build_map
    from logproc.recipes import load_recipe

    name = args.recipe_file or args.recipe
    recipe = load_recipe(name)
    base = Path(name).parent if Path(name).suffix == ".toml" else Path.cwd()

    def pick(given: Path | None, key: str) -> Path | None:
        if given is not None:
            return given
        value = getattr(recipe.run, key)
        return (base / value) if value else None

    map_rec, mission = pick(args.map_recording, "map_recording"), pick(args.mission, "mission_recording")
    if map_rec is None or mission is None:
        raise RecipeError(
            "no map or mission recording given",
            path=name,
            hint="pass --map-recording and --mission, or set them in the recipe's [run] table",
        )
    gt = pick(args.gt, "ground_truth")
    work = args.work_dir or pick(None, "work_dir") or Path(f"run-{recipe.name}")
    check_outputs(
        [map_rec, mission, gt, args.poses, recipe_file(name), *extrinsic_files(args)],
        files=[work / "localized.mcap", args.rrd],
        folders=[work, work / "map"],
        error=RecipeError,
    )
    extrinsic, imu_extrinsic = extrinsics_from(args)
    work.mkdir(parents=True, exist_ok=True)
    observer = observer_from(args, f"run {recipe.name}")
    try:
        built = build_map(
            map_rec, work / "map", recipe, ReadOptions(pose_file=args.poses, extrinsic=extrinsic),
            overwrite=args.overwrite, quiet=args.quiet, observer=observer,
        )
        if not args.quiet:
            for line in built.warnings:
                print(f"logproc: warning: {line}", file=sys.stderr)
        map_dropped = built.frames_dropped
        s = built.statistics
        lost = f", {map_dropped} frames dropped while reading" if map_dropped else ""
        print(f"map: {s.num_frames} frames, {s.num_points} points, reprojection error {s.mean_reprojection_error_px:.3f} px{lost}")
        loc = localize(
            mission, work / "map", work / "localized.mcap", recipe, ReadOptions(imu_extrinsic=imu_extrinsic), copy_input=args.copy_input,
            annotate=args.annotate, overwrite=args.overwrite, quiet=args.quiet, observer=observer,
        )
    finally:
        if observer is not None:
            observer.close()
    from logproc.cli.localize import print_summary
    from logproc.eval.files import evaluate_files

    print_summary(loc, quiet=args.quiet)
    if gt is not None:
        sys.stdout.write(evaluate_files(loc.output, gt, work))
    return 0
