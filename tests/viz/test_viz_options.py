"""Viewer options shared by `logproc view` and the pipeline commands."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from logproc.errors import VizError
from logproc.viz.options import SPAWN, add_viewer_arguments, logger_from_args


def _parse(argv: list[str], *, rerun_flag: bool = True) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_viewer_arguments(parser, rerun_flag=rerun_flag)
    return parser.parse_args(argv)


def test_no_viewer_option_gives_no_logger() -> None:
    assert logger_from_args(_parse([])) is None
    assert _parse(["--rerun"]).rerun == SPAWN
    assert _parse(["--rerun", "h:1"]).rerun == "h:1"


def test_rrd_option_builds_a_file_logger(tmp_path: Path) -> None:
    rrd = tmp_path / "a.rrd"
    logger = logger_from_args(_parse(["--rrd", str(rrd), "--image-every", "4", "--world-up=-y"]))
    assert logger is not None
    assert (logger.image_every, logger.world_up, logger.rrd_path) == (4, "-y", rrd)
    logger.close()
    assert rrd.is_file() and rrd.stat().st_size > 0


def test_conflicting_or_bad_options(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(VizError, match="different viewers"):
        logger_from_args(_parse(["--rerun", "a:1", "--connect", "b:2"]))
    with pytest.raises(SystemExit):
        _parse(["--image-every", "0"])
    assert ">= 1" in capsys.readouterr().err
