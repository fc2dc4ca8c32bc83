"""``logproc demo``: the built-in example, end to end on a simulated underwater mission."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXAMPLES = """\
  logproc demo                                 # into ./demo_out
  logproc demo --out demo_out --rrd demo.rrd   # also a Rerun recording
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder (default demo_out)")
    parser.add_argument("--frames", type=int, default=40, help="frames per pass (map and mission)")
    parser.add_argument("--size", default="480x360", metavar="WxH", help="image size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--recipe", default="default", help="recipe preset or TOML file")
    parser.add_argument("--rrd", type=Path, metavar="FILE.rrd", help="also save a Rerun recording")
    parser.add_argument("--overwrite", action="store_true", help="redo everything, ignoring caches")


def run(args: argparse.Namespace) -> int:
    from logproc.cli._options import recipe_file
    from logproc.cli.localize import print_summary
    from logproc.errors import SynthError
    from logproc.eval.files import evaluate_files
    from logproc.files import check_outputs
    from logproc.localization.run import localize
    from logproc.mapping.build import build_map
    from logproc.recipes import load_recipe
    from logproc.synth.mission import SynthConfig, simulate

    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError as err:
        raise SynthError(f"--size must be WxH, got {args.size!r}") from err
    recipe = load_recipe(args.recipe)
    out: Path = args.out
    check_outputs([recipe_file(args.recipe)], files=[args.rrd], folders=[out], error=SynthError)

    def say(text: str) -> None:
        if not args.quiet:
            print(text, file=sys.stderr)

    say(f"demo: simulating an underwater site, {args.frames} survey + {args.frames} mission frames at {width}x{height}")
    sim = simulate(
        SynthConfig(env="underwater", frames=args.frames, width=width, height=height, seed=args.seed),
        out / "sim", overwrite=args.overwrite, quiet=args.quiet,
    )
    say("demo: building the map from the survey (poses from its /gt/camera_pose topic)")
    built = build_map(sim.map_path, out / "map", recipe, overwrite=args.overwrite, quiet=args.quiet)
    s = built.statistics
    print(f"map: {s.num_frames} frames, {s.num_points} points, mean track length {s.mean_track_length:.2f}, "
          f"reprojection error {s.mean_reprojection_error_px:.3f} px -> {out / 'map'}")
    observer = None
    if args.rrd:
        from logproc.viz.log import RerunLogger

        observer = RerunLogger(rrd_path=args.rrd, recording_name="logproc demo")
    try:
        say("demo: localizing the mission")
        loc = localize(
            sim.mission_path, out / "map", out / "localized.mcap", recipe,
            copy_input=True, overwrite=args.overwrite, quiet=args.quiet, observer=observer,
        )
    finally:
        if observer is not None:
            observer.close()
    print_summary(loc)
    sys.stdout.write(evaluate_files(loc.output, sim.mission_gt_tum, out))
    print(f"\nopen the annotated recording {loc.output} in Foxglove, or run "
          f"`logproc view {loc.output} --map {out / 'map'} --gt {sim.mission_gt_tum} --rrd demo.rrd`")
    return 0
