"""``--json [FILE.json]``, one convention for every command that reports something.

``--json`` alone prints the JSON on stdout instead of the text report (for ``jq`` and
scripts); ``--json FILE.json`` writes it to that file and the text still goes to stdout.
FILE must end in ``.json``: a recording given after a bare ``--json`` is then an argparse
error rather than a file overwritten with JSON.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from logproc.errors import LogprocError

STDOUT = "-"


def json_target(text: str) -> str:
    """argparse type of ``--json``'s optional value: ``-`` or a ``*.json`` path."""
    if text == STDOUT or text.lower().endswith(".json"):
        return text
    raise argparse.ArgumentTypeError(
        f"{text!r} is not a .json file name (give FILE.json, or put a bare --json after the "
        "positional arguments)"
    )


def add_json_option(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument(
        "--json",
        nargs="?",
        const=STDOUT,
        default=None,
        type=json_target,
        metavar="FILE.json",
        help=f"{what} as JSON: on stdout instead of the text (bare --json), or into FILE.json",
    )


def to_stdout(target: str | None) -> bool:
    """True when ``--json`` asked for JSON on stdout (the text report is then left out)."""
    return target == STDOUT


def emit_json(target: str, text: str) -> None:
    """``text`` (serialized JSON, newline-terminated) to stdout or, atomically, to the file."""
    if target == STDOUT:
        sys.stdout.write(text)
        return
    from logproc.files import write_atomic

    try:
        write_atomic(Path(target), text)
    except OSError as err:
        raise LogprocError(f"cannot write the JSON ({err.strerror})", path=target) from err
