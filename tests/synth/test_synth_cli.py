"""``logproc synth`` on the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from logproc.cli import main


def test_synth_command_writes_the_outputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sim"
    rc = main(["synth", "--env", "planetary", "--out", str(out), "--frames", "3", "--size", "160x120", "--format", "bag2", "-q"])
    assert rc == 0
    assert (out / "map").is_dir() and (out / "mission").is_dir() and (out / "mission_gt.tum").is_file()
    text = capsys.readouterr()
    assert "written" in text.out and text.err == ""  # quiet: no progress lines
    assert main(["synth", "--env", "planetary", "--out", str(out), "--frames", "3", "--size", "160x120", "--format", "bag2", "-q"]) == 0
    assert "up to date" in capsys.readouterr().out


def test_mission_frames_make_a_longer_mission_over_the_same_survey(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sim"
    assert main(["synth", "--out", str(out), "--frames", "3", "--mission-frames", "7", "--size", "160x120", "-q"]) == 0
    assert "3 + 7 frames" in capsys.readouterr().out
    assert len((out / "mission_gt.tum").read_text().splitlines()) == 7 and len((out / "map_gt.tum").read_text().splitlines()) == 3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--size", "640by480"], "bad --size"),
        (["--frames", "1"], "at least 2 frames"),
        (["--mission-frames", "1"], "at least 2 frames"),
        (["--texture", "/no/such.png"], "/no/such.png: texture image not found"),
    ],
)
def test_bad_input_is_one_line_and_exit_1(args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["synth", "--out", str(tmp_path / "x"), *args])
    err = capsys.readouterr().err
    assert rc == 1
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
