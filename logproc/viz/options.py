"""Viewer options shared by ``logproc view`` and the pipeline commands (``map``, ``localize``,
``run``): add them with :func:`add_viewer_arguments`, build the logger with
:func:`logger_from_args` (None when no viewer option was given). Imports no rerun.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from logproc.errors import VizError
from logproc.viz.entities import UP_AXES

if TYPE_CHECKING:
    from logproc.viz.log import RerunLogger

SPAWN = "spawn"


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a number >= 1, got {value}")
    return value


def add_viewer_arguments(parser: argparse.ArgumentParser, *, rerun_flag: bool = False) -> None:
    """Add ``--rrd``, ``--spawn``, ``--connect``, ``--image-every``, ``--memory-limit``,
    ``--world-up`` (and ``--rerun [ADDR]`` for the pipeline commands when ``rerun_flag``)."""
    group = parser.add_argument_group("Rerun viewer")
    if rerun_flag:
        group.add_argument(
            "--rerun",
            nargs="?",
            const=SPAWN,
            default=None,
            metavar="ADDR",
            help="show the run live in Rerun: spawn a viewer, or connect to one at ADDR (host:port)",
        )
    group.add_argument("--rrd", metavar="FILE", help="save the Rerun recording to FILE (.rrd)")
    group.add_argument("--spawn", action="store_true", help="spawn a Rerun viewer and stream to it")
    group.add_argument(
        "--connect", metavar="ADDR", help="stream to a running Rerun viewer at ADDR (host:port or URL)"
    )
    group.add_argument(
        "--image-every",
        type=_positive_int,
        default=1,
        metavar="N",
        help="log every N-th camera image (poses and stats are logged for every frame; default 1)",
    )
    group.add_argument(
        "--memory-limit",
        metavar="SIZE",
        help="memory limit of a spawned viewer, e.g. 2GB or 50%%; it drops the oldest data first",
    )
    group.add_argument(
        "--world-up",
        choices=UP_AXES,
        help="map axis shown as up in 3-D, e.g. +z or --world-up=-y (default: guessed from the map cameras)",
    )


def logger_from_args(
    args: argparse.Namespace,
    *,
    application_id: str = "logproc",
    recording_name: str | None = None,
    properties: dict[str, str | int | float] | None = None,
) -> RerunLogger | None:
    """The logger the options ask for, or None when none of them asks for a viewer or file."""
    rerun_opt = getattr(args, "rerun", None)
    spawn = bool(getattr(args, "spawn", False)) or rerun_opt == SPAWN
    connect = getattr(args, "connect", None)
    if rerun_opt not in (None, SPAWN):
        if connect is not None and connect != rerun_opt:
            raise VizError("--rerun ADDR and --connect ADDR name different viewers")
        connect = rerun_opt
    rrd = getattr(args, "rrd", None)
    if not spawn and connect is None and rrd is None:
        return None
    from logproc.viz.log import RerunLogger

    return RerunLogger(
        application_id=application_id,
        rrd_path=rrd,
        spawn=spawn,
        connect=connect,
        memory_limit=getattr(args, "memory_limit", None),
        image_every=int(getattr(args, "image_every", 1)),
        world_up=getattr(args, "world_up", None),
        recording_name=recording_name,
        properties=properties,
    )
