"""Shell habits: every --help has examples that parse, --help and ``info`` import no heavy
module, ``--json [FILE.json]`` means the same everywhere."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from logproc.cli import EXAMPLES, SUBCOMMANDS, _load, build_parser, main
from logproc.geometry import Camera
from logproc.io import RecordingWriter

HEAVY = ("torch", "cv2", "rerun", "pycolmap", "h5py")


def _example_argvs(text: str) -> list[list[str]]:
    out = []
    for line in text.splitlines():
        words = shlex.split(line, comments=True)
        assert words[0] == "logproc", line
        out.append(words[1:])
    return out


@pytest.mark.parametrize("command", sorted(SUBCOMMANDS))
def test_every_example_parses(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    module = _load(SUBCOMMANDS[command][0])
    argvs = _example_argvs(module.EXAMPLES)
    assert argvs and all(argv[0] == command for argv in argvs)
    for argv in argvs:
        args = build_parser(command).parse_args(argv)  # SystemExit (a failure) if not
        assert args.command == command
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    help_text = capsys.readouterr().out
    assert "examples:\n  logproc " + command in help_text


def test_top_level_examples_parse(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in _example_argvs(EXAMPLES):
        build_parser(argv[0]).parse_args(argv)
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "examples:\n  logproc info " in capsys.readouterr().out


def test_static_names_agree_with_the_stages() -> None:
    from logproc.batch.executors import EXECUTORS
    from logproc.cli.batch import EXECUTOR_NAMES
    from logproc.cli.features import EXTRACTOR_NAMES, PRESET_NAMES
    from logproc.frontend.features import EXTRACTORS, PRESETS

    assert tuple(EXTRACTORS) == EXTRACTOR_NAMES
    assert tuple(sorted(PRESETS)) == PRESET_NAMES
    assert tuple(EXECUTORS) == EXECUTOR_NAMES


def _recording(path: Path) -> Path:
    cam = Camera(8, 6, 5.0, 5.0, 3.5, 2.5)
    with RecordingWriter(path, "mcap-ros2") as w:
        for i in range(3):
            t = 1_700_000_000_000_000_000 + i * 100_000_000
            w.write_camera_info("/cam/camera_info", t, t, cam, "camera")
            w.write_image("/cam/image", t, t, np.full((6, 8), 10 * i, np.uint8), "camera")
    return path


def test_help_and_info_import_no_heavy_module(tmp_path: Path) -> None:
    rec = _recording(tmp_path / "r.mcap")
    script = f"""
import contextlib, io, sys
from logproc.cli import SUBCOMMANDS, main
for argv in [["--help"]] + [[c, "--help"] for c in SUBCOMMANDS]:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        main(argv)
with contextlib.redirect_stdout(io.StringIO()):
    assert main(["info", {str(rec)!r}, "-q"]) == 0
print(" ".join(m for m in {HEAVY!r} if m in sys.modules))
"""
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    )
    assert done.stdout.strip() == ""


def test_json_alone_prints_json_instead_of_text(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = _recording(tmp_path / "r.mcap")
    assert main(["info", str(rec), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["messages"] == 6
    out = tmp_path / "info.json"
    assert main(["info", str(rec), "--json", str(out)]) == 0
    assert "messages:  6" in capsys.readouterr().out  # the text report, and the file
    assert json.loads(out.read_text())["messages"] == 6


def test_json_takes_only_a_json_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = _recording(tmp_path / "r.mcap")
    before = rec.read_bytes()
    with pytest.raises(SystemExit) as done:
        main(["info", "--json", str(rec)])  # the recording is not taken as the JSON file
    assert done.value.code == 2
    assert "not a .json file name" in capsys.readouterr().err
    assert rec.read_bytes() == before


def test_eval_json_alone_is_the_report_on_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gt = tmp_path / "gt.tum"
    gt.write_text("".join(f"{1000 + i}.0 {i} 0 0 0 0 0 1\n" for i in range(5)))
    assert main(["eval", str(gt), "--gt", str(gt), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)  # JSON only: no markdown table before it
    assert doc["counts"]["associated"] == 5


def test_global_options_before_the_command() -> None:
    from logproc.cli import _selected, build_parser

    argv = ["--threads", "2", "--quiet", "info", "rec.mcap"]
    assert _selected(argv) == "info"
    args = build_parser("info").parse_args(argv)
    assert args.threads == 2 and args.quiet and args.command == "info"
    after = build_parser("info").parse_args(["info", "rec.mcap", "--threads", "3"])
    assert after.threads == 3
