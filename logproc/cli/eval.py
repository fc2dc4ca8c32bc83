"""``logproc eval EST --gt GT``: score estimated poses against ground truth."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from logproc.cli._json import add_json_option, emit_json, to_stdout
from logproc.errors import EvalError
from logproc.files import check_outputs
from logproc.geometry import NS_PER_S

EXAMPLES = """\
  logproc eval out.mcap --gt query_gt.tum --json report.json --markdown report.md --plots plots/
  logproc eval est.tum --gt map.mcap --gt-topic /gt/camera_pose --thresholds 0.1,5 0.5,15
  logproc eval out.mcap --gt gt.tum --t-offset 0.02 --json   # the report as JSON on stdout
  logproc eval out.mcap --gt euroc.mcap --gt-topic /gt/body_pose --extrinsic tf:imu0
"""


def _threshold(text: str) -> tuple[float, float]:
    try:
        t, r = (float(v) for v in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not METRES,DEGREES (e.g. 0.1,5)"
        ) from err
    return t, r


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("est", type=Path, metavar="EST",
                        help="estimate: an output recording (/logproc/camera_pose) or a TUM file")
    parser.add_argument("--gt", type=Path, required=True,
                        help="ground truth: a TUM file or a recording with a pose topic")
    parser.add_argument("--gt-topic", default=None,
                        help="pose topic of a GT recording (default: the reader's choice)")
    parser.add_argument("--extrinsic", metavar="auto|none|tf:FRAME|FILE",
                        help="the GT poses' body_from_cam, as for `logproc map` (default auto: a GT "
                        "recording's /tf_static from the poses' frame to the camera's; a TUM file "
                        "takes only FILE)")
    parser.add_argument("--est-topic", default="/logproc/camera_pose",
                        help="pose topic of an EST recording (default: %(default)s)")
    parser.add_argument("--thresholds", nargs="+", type=_threshold, metavar="T,R",
                        help="(metres,degrees) pairs; default: the bench case's, else 0.1,5 0.5,15")
    parser.add_argument("--t-max-diff", type=float, default=0.001, metavar="S",
                        help="association tolerance in seconds (default: %(default)s)")
    parser.add_argument("--t-offset", type=float, default=0.0, metavar="S",
                        help="seconds added to the estimate stamps (default: 0)")
    parser.add_argument("--align", choices=("none", "se3", "sim3"), default="none",
                        help="Umeyama alignment of the estimate (default: none, the map frame "
                        "is the GT frame)")
    parser.add_argument("--rpe-delta", type=int, default=1, metavar="N",
                        help="RPE step in associated frames (default: 1)")
    add_json_option(parser, "the report")
    parser.add_argument("--markdown", type=Path, metavar="FILE", help="write the markdown tables")
    parser.add_argument("--plots", type=Path, metavar="DIR", help="write PNG plots into DIR")
    parser.add_argument("--plot-plane", choices=("auto", "xy", "xz", "yz"), default="auto",
                        help="world plane of the top-down plot (default: drop the flattest axis)")


def run(args: argparse.Namespace) -> int:
    from logproc.eval.manifest import thresholds_for_file
    from logproc.eval.metrics import (
        DEFAULT_THRESHOLDS,
        EvalConfig,
        Threshold,
        evaluate,
        looks_inverted,
    )
    from logproc.eval.report import result_to_dict, to_markdown, write_markdown
    from logproc.eval.sources import load_estimate, load_ground_truth
    from logproc.io.extrinsics import Extrinsic
    from logproc.io.options import extrinsic_files

    extrinsic = Extrinsic.parse(args.extrinsic, "--extrinsic")
    check_outputs(
        [args.est, args.gt, *extrinsic_files(args)], files=[args.json, args.markdown], folders=[args.plots], error=EvalError
    )
    if args.t_max_diff < 0:
        raise EvalError(f"--t-max-diff must be >= 0, got {args.t_max_diff}")
    gt_case = thresholds_for_file(args.gt) if args.gt.is_file() else None
    if args.thresholds:
        thresholds = tuple(Threshold(t, r) for t, r in args.thresholds)
        origin = "command line"
    elif gt_case is not None:
        thresholds, origin = gt_case[1], f"bench case {gt_case[0]}"
    else:
        thresholds, origin = DEFAULT_THRESHOLDS, "paper defaults"
    config = EvalConfig(
        thresholds=thresholds,
        t_max_diff_ns=round(args.t_max_diff * NS_PER_S),
        t_offset_ns=round(args.t_offset * NS_PER_S),
        align=args.align,
        rpe_delta=args.rpe_delta,
    )
    gt = load_ground_truth(args.gt, topic=args.gt_topic, extrinsic=extrinsic)
    for line in gt.warnings:
        print(f"logproc eval: warning: {args.gt}: {line}", file=sys.stderr)
    est = load_estimate(args.est, topic=args.est_topic)
    meta: dict[str, object] = {
        "label": args.est.name,
        "estimate": est.describe(),
        "ground_truth": gt.describe(),
        "thresholds_from": origin,
    }
    res = evaluate(gt.trajectory, est.trajectory, config, results=est.results, meta=meta)
    if res.n_matched == 0 and len(est.trajectory):
        # As evo: nothing to score is an error, not a 0 % report. (An estimate without any
        # pose, every frame failed, is scored: 0 % recall.)
        raise EvalError(
            f"none of the {len(est.trajectory)} estimated poses lies within {args.t_max_diff} s "
            f"of a GT stamp of {args.gt}",
            path=args.est,
            hint="check --t-offset / --t-max-diff and the time base of both files",
        )
    if looks_inverted(gt.trajectory, est.trajectory, res):
        print(
            f"logproc eval: warning: {args.est}: the estimate scores far better inverted; its "
            "poses look like cam_from_world, but world_from_cam (camera-to-map) is expected",
            file=sys.stderr,
        )
    text = to_markdown(res, title=f"{args.est.name} vs {args.gt.name} (thresholds: {origin})")
    if not to_stdout(args.json):
        sys.stdout.write(text)
    if args.json is not None:
        emit_json(args.json, json.dumps(result_to_dict(res), indent=1, allow_nan=False) + "\n")
    if args.markdown:
        write_markdown(args.markdown, text)
    if args.plots:
        from logproc.eval.plots import write_plots

        for path in write_plots(res, args.plots, plane=args.plot_plane):
            if not args.quiet:
                print(f"wrote {path}", file=sys.stderr)
    return 0
