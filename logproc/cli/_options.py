"""Options shared by the pipeline commands (``map``, ``localize``, ``run``).

Recording options come from :mod:`logproc.io.options` and viewer options from
:mod:`logproc.viz.options`, so every command spells them the same way.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from logproc.errors import FeatureError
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
    "name_frames_file",
    "read_options",
    "recipe_file",
    "recipe_from",
]


def add_recording_options(parser: argparse.ArgumentParser, *, poses: bool = False) -> None:
    _add_recording_options(parser, extrinsics=True)
    if poses:
        parser.add_argument(
            "--poses", type=Path, metavar="FILE.tum",
            help="map poses from a TUM file (t tx ty tz qx qy qz qw, world_from_cam) instead of a topic",
        )


def add_recipe_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--recipe", default="default", help=f"a preset ({', '.join(preset_names())}) or a TOML file"
    )


@contextlib.contextmanager
def name_frames_file(recording: Path) -> Iterator[None]:
    """A feature error about a frame that names no file is about ``recording``'s frames (the
    only images these commands extract features from): name it."""
    try:
        yield
    except FeatureError as err:
        if err.path is None:
            err.path = str(recording)
        raise


def recipe_file(name: str | None) -> Path | None:
    """The recipe's TOML file when ``name`` is one (an input to protect), else None (a preset)."""
    return Path(name) if name and Path(name).is_file() else None


def recipe_from(args: argparse.Namespace) -> Recipe:
    return load_recipe(args.recipe)


def observer_from(args: argparse.Namespace, name: str) -> RerunLogger | None:
    return logger_from_args(args, recording_name=name)
