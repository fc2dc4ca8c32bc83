"""Render the hard-scene suite (benchmarks/hard_scenes.toml) into a bench folder.

One folder per scene and seed (DIR/<scene>-tune0, DIR/<scene>-report0, ...) and
DIR/manifest.json in the shared bench format, so that

    logproc bench --bench-dir DIR --configs default

runs on it unchanged. Settings are chosen on the "tune" seeds and reported on the "report"
seeds; the "holdout" seeds check, once, settings chosen on both ("unseen": the same, for
settings chosen after the holdout seeds were looked at; "fresh": after the unseen ones). Cases already rendered with
the same config are skipped. Photo textures come from the data folder (default
../shared/data beside the repository), only for scenes that have them.

    python benchmarks/hard_scenes.py --out DIR [--seeds tune|report|holdout|unseen|fresh|all] [--scenes a,b]
        [--quick | --frames N --size WxH] [--data-dir PATH] [--overwrite]

--quick renders the small version (30 frames per pass, 480x360); without it each scene's
own size (72 frames, 640x480). Prints one line per case (render and coverage seconds, D,
coverage of the mission by the survey) and writes DIR/render_times.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from logproc import files
from logproc.errors import LogprocError
from logproc.synth.suite import SEED_SETS, CaseReport, load_suite, parse_size, render_suite

REPO = Path(__file__).resolve().parents[1]
SUITE = REPO / "benchmarks" / "hard_scenes.toml"
DATA_DIR = REPO.parent / "shared" / "data"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--out", required=True, type=Path, metavar="DIR", help="the bench folder to write")
    parser.add_argument("--seeds", choices=(*SEED_SETS, "all"), default="all", help="which seed set (default all)")
    parser.add_argument("--scenes", default=None, metavar="A,B", help="only these scenes (default all)")
    parser.add_argument("--quick", action="store_true", help="the quick version (the suite's sizes.quick)")
    parser.add_argument("--frames", type=int, default=None, metavar="N", help="frames per pass (overrides the scenes')")
    parser.add_argument("--size", default=None, metavar="WxH", help="image size (overrides the scenes')")
    parser.add_argument("--data-dir", type=Path, default=DATA_DIR, metavar="PATH", help=f"photo textures' folder (default {DATA_DIR})")
    parser.add_argument("--suite", type=Path, default=SUITE, metavar="TOML", help="the suite manifest")
    parser.add_argument("--overwrite", action="store_true", help="render again even if up to date")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)
    try:
        suite = load_suite(args.suite)
        frames, size = args.frames, parse_size(args.size) if args.size else None
        if args.quick:
            if "quick" not in suite.sizes:
                parser.error("the suite has no [sizes.quick]")
            q_frames, q_size = suite.sizes["quick"]
            frames, size = frames or q_frames, size or q_size
        sets = SEED_SETS if args.seeds == "all" else (args.seeds,)
        names = [n for n in args.scenes.split(",") if n] if args.scenes else None
        cases = suite.cases(sets, names)
        times: dict[str, dict[str, float | bool]] = {}

        def show(r: CaseReport) -> None:
            cov = r.entry["coverage"]
            state = "up to date" if r.skipped else f"rendered in {r.render_s:.1f} s"
            print(
                f"{r.case:28s} {state:20s} coverage check {r.coverage_s:5.1f} s  D {r.entry['scene_scale']['D']:.3f} m  "
                f"mission seen by the survey: min {cov['query_min']:.2f} median {cov['query_median']:.2f}",
                flush=True,
            )
            times[r.case] = {"render_s": round(r.render_s, 2), "coverage_s": round(r.coverage_s, 2), "skipped": r.skipped}

        print(f"{len(cases)} cases into {args.out} (load {os.getloadavg()[0]:.1f})", flush=True)
        render_suite(
            suite, args.out, cases, frames=frames, size=size, data_dir=args.data_dir,
            overwrite=args.overwrite, quiet=args.quiet, on_case=show,
        )
        files.write_atomic(args.out / "render_times.json", json.dumps(times, indent=1) + "\n")
    except LogprocError as err:
        print(f"hard_scenes: error: {err.one_line()}", file=sys.stderr)
        return 1
    print(f"manifest: {args.out / 'manifest.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
