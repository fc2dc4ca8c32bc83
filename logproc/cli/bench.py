"""``logproc bench``: run configurations on every benchmark case, print one results table."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXAMPLES = """\
  logproc bench --configs gt                   # every bench case's GT against itself: 100 %
  logproc bench --configs gt,file:runs/{case}.tum,default --cases temple,dino
  logproc bench --list
"""


def _csv(text: str) -> list[str]:
    return [p.strip() for p in text.split(",") if p.strip()]


def configure(parser: argparse.ArgumentParser) -> None:
    from logproc.bench.runner import DEFAULT_RECIPES_DIR, DEFAULT_RESULTS, DEFAULT_WORK_DIR
    from logproc.eval.manifest import BENCH_DIR_ENV

    parser.add_argument("--bench-dir", type=Path, default=None,
                        help=f"folder with manifest.json (default: ${BENCH_DIR_ENV}, else "
                        "../shared/bench)")
    parser.add_argument("--configs", type=_csv, default=["all"], metavar="A,B,...",
                        help="configurations: gt, file:PATTERN ({case} replaced), recipe names, "
                        "'recipes' (every recipe) or 'all' (gt + every recipe; the default)")
    parser.add_argument("--cases", type=_csv, default=None, metavar="A,B,...",
                        help="only these cases (default: every accuracy case)")
    parser.add_argument("--recipes-dir", type=Path, default=DEFAULT_RECIPES_DIR,
                        help="where recipe configurations are found (default: recipes/)")
    parser.add_argument("--work-dir", type=Path, default=DEFAULT_WORK_DIR,
                        help="per-run outputs, one folder per configuration and case "
                        "(default: benchmarks/results/tmp/bench)")
    parser.add_argument("--out", type=Path, default=DEFAULT_RESULTS,
                        help="results JSON; the table goes beside it as .md "
                        "(default: benchmarks/results/eval_bench.json)")
    parser.add_argument("--plots", action="store_true", help="write each run's plots")
    parser.add_argument("--overwrite", action="store_true",
                        help="delete each run's folder first (recomputes cached pipeline work)")
    parser.add_argument("--timeout-s", type=float, default=3600.0,
                        help="per-run time limit (default: %(default)s)")
    parser.add_argument("--collect", action="store_true",
                        help="build the table from the runs already in --work-dir (e.g. of a "
                        "stopped bench), run nothing")
    parser.add_argument("--list", action="store_true",
                        help="list the configurations and cases, run nothing")


def run(args: argparse.Namespace) -> int:
    from logproc.bench.runner import (
        collect_bench,
        expand_configurations,
        known_recipes,
        run_bench,
        write_results,
    )
    from logproc.errors import EvalError
    from logproc.eval.manifest import default_bench_dir, load_manifest
    from logproc.files import check_outputs

    bench_dir = args.bench_dir or default_bench_dir()
    out = Path(args.out)
    check_outputs(
        [bench_dir, args.recipes_dir], files=[out, out.with_suffix(".md")], folders=[args.work_dir], error=EvalError
    )
    manifest = load_manifest(bench_dir)
    if args.list:
        print("configurations: gt, file:PATTERN, " + ", ".join(known_recipes(args.recipes_dir)))
        print("cases: " + ", ".join(c.name for c in manifest.cases))
        for name, why in manifest.skipped.items():
            print(f"skipped case {name}: {why}")
        return 0
    configs = expand_configurations(args.configs, args.recipes_dir)
    if args.collect:
        results = collect_bench(manifest, configs, cases=args.cases, recipes_dir=args.recipes_dir, work_dir=args.work_dir)
        sys.stdout.write(results.table())
        json_path, md_path = write_results(results, args.out)
        if not args.quiet:
            print(f"wrote {json_path} and {md_path}", file=sys.stderr)
        return 0 if all(r.ok for r in results.runs) else 1
    results = run_bench(
        manifest,
        configs,
        cases=args.cases,
        recipes_dir=args.recipes_dir,
        work_dir=args.work_dir,
        plots=args.plots,
        overwrite=args.overwrite,
        timeout_s=args.timeout_s,
        quiet=args.quiet,
    )
    sys.stdout.write(results.table())
    json_path, md_path = write_results(results, args.out)
    if not args.quiet:
        print(f"wrote {json_path} and {md_path}", file=sys.stderr)
    failed = sum(not r.ok for r in results.runs)
    return 0 if failed == 0 else 1
