"""``logproc batch``: localize the many missions of a campaign, in-process or on Ray."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXAMPLES = """\
  logproc batch campaign.toml                  # in this process, one mission after the other
  logproc batch campaign.toml --executor ray --num-cpus 4
  logproc batch campaign.toml --executor ray --address HEAD:6379 --chunk-frames 500
"""


#: logproc.batch.executors.EXECUTORS' names (importing it pulls torch in: not for --help).
EXECUTOR_NAMES = ("local", "ray")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("campaign", type=Path, metavar="CAMPAIGN.toml", help="campaign file: a map and [[missions]]")
    parser.add_argument(
        "--executor", choices=EXECUTOR_NAMES, default="local",
        help="local: in this process, one mission after the other; ray: one task per mission (or chunk) on Ray",
    )
    parser.add_argument(
        "--address", metavar="ADDR",
        help="Ray cluster to join (auto, HOST:6379 or ray://HOST:10001); default: start a local instance",
    )
    parser.add_argument("--num-cpus", type=int, metavar="N", help="CPUs of the local Ray instance (default: all)")
    parser.add_argument(
        "--chunk-frames", type=int, metavar="N",
        help="cut each mission into runs of N frames localized in parallel (0: whole missions; "
        "default: the campaign's chunk_frames)",
    )
    parser.add_argument("--overwrite", action="store_true", help="redo missions already done (and their caches)")


def run(args: argparse.Namespace) -> int:
    from logproc.batch import load_campaign, run_campaign, summary_markdown

    if args.address is not None and args.executor != "ray":
        from logproc.errors import BatchError

        raise BatchError("--address is for --executor ray")
    campaign = load_campaign(args.campaign)
    result = run_campaign(
        campaign, args.executor, address=args.address, num_cpus=args.num_cpus,
        chunk_frames=args.chunk_frames, overwrite=args.overwrite, quiet=args.quiet,
    )
    sys.stdout.write(summary_markdown(result))
    print(f"summary: {result.out_dir / 'summary.md'}, {result.out_dir / 'summary.json'}")
    if result.failed:
        names = ", ".join(o.name for o in result.failed)
        print(f"logproc: {len(result.failed)} of {len(result.outcomes)} missions failed: {names}", file=sys.stderr)
        return 1
    return 0
