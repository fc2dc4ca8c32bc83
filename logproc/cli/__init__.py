"""The ``logproc`` command line: thin, one module per subcommand.

Each subcommand module under ``logproc.cli`` has ``EXAMPLES`` (command lines shown under
``--help``; tests parse every one), ``configure(parser)`` and ``run(args) -> int``; its one-line
help is in :data:`SUBCOMMANDS`. Only the chosen command's module is imported, and modules import
torch, cv2, rerun, pycolmap and h5py inside ``run``, so ``--help`` and ``info`` stay fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import Protocol, cast

from logproc import __version__
from logproc.errors import LogprocError
from logproc.files import LOCK_HINT, describe_os_error, lock_held
from logproc.threads import configure_threads


class Subcommand(Protocol):
    #: ``logproc ...  # what it does`` lines, shown under "examples:" in the command's --help
    EXAMPLES: str

    def configure(self, parser: argparse.ArgumentParser) -> None: ...

    def run(self, args: argparse.Namespace) -> int: ...


#: command name -> (module under logproc.cli, one-line help). Explicit: no discovery magic.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "info": ("info", "show topics, counts, rates and detected streams of a recording"),
    "import-images": ("import_images", "turn an image folder (+ intrinsics, poses) into an MCAP"),
    "export": ("export", "export poses of a topic as TUM, KITTI, COLMAP or CSV"),
    "map": ("map", "build a map (3-D points, features, retrieval) from a posed mapping recording"),
    "map-info": ("map_info", "show a map's frames, points, track length, reprojection error"),
    "localize": ("localize", "localize every frame of a mission against a map; write the output MCAP"),
    "run": ("run", "map -> localize -> eval (-> viewer) for a map and a mission recording"),
    "demo": ("demo", "the built-in example: simulate an underwater mission, map, localize, evaluate"),
    "view": ("view", "show results (output MCAP, map, GT, IMU) in Rerun or save them as .rrd"),
    "eval": ("eval", "score estimated poses against ground truth (recall, errors, APE/RPE, plots)"),
    "bench": ("bench", "run configurations on every benchmark case and print the results table"),
    "features": ("features", "extract local features of a recording into a resumable HDF5 cache"),
    "match": ("match", "match frame pairs of one or two recordings: matches, inliers, timing"),
    "enhancer": ("enhancer", "train the self-supervised image enhancer on recordings (or show one)"),
    "enhance": ("enhance", "write a recording's images enhanced (learned or CLAHE) as a new channel"),
    "synth": ("synth", "simulate a survey + a mission (underwater, planetary, indoor) with exact GT"),
    "batch": ("batch", "localize and evaluate every mission of a campaign against one map, locally or on Ray"),
}


def _common(parser: argparse.ArgumentParser, default: object = False) -> None:
    parser.add_argument("--quiet", "-q", action="store_true", default=default, help="no progress output")
    parser.add_argument("--debug", action="store_true", default=default, help="show tracebacks on errors")
    parser.add_argument(
        "--threads", type=int, metavar="N", default=None if default is False else default,
        help="CPU threads for the numeric libraries (default: the CPUs this process may use)",
    )


EXAMPLES = """\
  logproc info survey.mcap                     # what is in it, which topics were detected
  logproc map survey.mcap -o site_map          # a map from a posed survey recording
  logproc localize mission.mcap --map site_map -o localized.mcap --copy-input
  logproc eval localized.mcap --gt mission_gt.tum --plots plots/
  logproc view localized.mcap --map site_map --rrd run.rrd
  logproc demo --out demo_out                  # the built-in example, end to end
"""


def _epilog(examples: str) -> str:
    return "examples:\n" + examples.rstrip("\n")


def build_parser(chosen: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the ``chosen`` command's options are configured (its module imported)."""
    parser = argparse.ArgumentParser(
        prog="logproc",
        description="Localize every camera frame of a robot recording against a map "
        "built from an earlier recording.",
        epilog=_epilog(EXAMPLES) + "\n\nlogproc COMMAND --help shows a command's options.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"logproc {__version__}")
    _common(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(
            name,
            help=help_text,
            description=help_text,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        _common(p, argparse.SUPPRESS)  # given before the command, the main parser's value stays
        p.set_defaults(_module=module)
        if name == chosen:
            command = _load(module)
            command.configure(p)
            p.epilog = _epilog(command.EXAMPLES)
    return parser


def _load(module: str) -> Subcommand:
    return cast(Subcommand, importlib.import_module(f"logproc.cli.{module}"))


#: options before the command that take a value (skipped when looking for the command)
_VALUED = ("--threads",)


def _selected(argv: Sequence[str]) -> str | None:
    skip = False
    for arg in argv:
        if skip:
            skip = False
            continue
        if arg in SUBCOMMANDS:
            return arg
        if arg in _VALUED:
            skip = True
            continue
        if not arg.startswith("-"):
            return None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    chosen = _selected(argv)
    parser = build_parser(chosen)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if args.threads is not None and args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    configure_threads(args.threads)
    try:
        return _load(args._module).run(args)
    except LogprocError as err:
        if args.debug:
            raise
        if isinstance(err.__cause__, OSError) and lock_held(err.__cause__):
            err.hint = LOCK_HINT
        print(f"logproc: error: {err.one_line()}", file=sys.stderr)
        return 1
    except OSError as err:  # disk full, permissions, ...: what no subsystem turned into its error
        if args.debug:
            raise
        name, problem = describe_os_error(err)
        print(f"logproc: error: {LogprocError(problem, path=name).one_line()}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("logproc: interrupted (caches keep finished work; rerun to resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
