"""Options shared by the pipeline commands (``map``, ``localize``, ``run``).

Recording options come from :mod:`logproc.io.options` and viewer options from
:mod:`logproc.viz.options`, so every command spells them the same way.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from logproc.io.options import add_recording_options as _add_recording_options
from logproc.io.options import read_options
from logproc.recipes import Recipe, load_recipe, preset_names
from logproc.viz.options import add_viewer_arguments, logger_from_args

if TYPE_CHECKING:
    from logproc.viz.log import RerunLogger

__all__ = [
    "add_recipe_option",
    "add_recording_options",
    "add_viewer_arguments",
    "logger_from_args",
    "read_options",
    "recipe_from",
]


def add_recording_options(parser: argparse.ArgumentParser, *, poses: bool = False) -> None:
    _add_recording_options(parser)
    if poses:
        parser.add_argument(
            "--poses", type=Path, metavar="FILE.tum",
            help="map poses from a TUM file (t tx ty tz qx qy qz qw, world_from_cam) instead of a topic",
        )


def add_recipe_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--recipe", default="default", help=f"a preset ({', '.join(preset_names())}) or a TOML file"
    )


def recipe_from(args: argparse.Namespace) -> Recipe:
    return load_recipe(args.recipe)


def observer_from(args: argparse.Namespace, name: str) -> RerunLogger | None:
    return logger_from_args(args, recording_name=name)
