"""Fault injection: every bad input and fault of issue 19 is refused before any work, counted
as a loss, or a one-line error naming the file; never a traceback, a hang or a lost input.

Fixtures are written by the tests (logproc's own writer, see io_fixtures.py)."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path

import cv2
import pytest
from io_fixtures import CAM, DT, T0, Spec, image, pose

from logproc.cli import main
from logproc.io import write_calibration, write_tum
from logproc.records import PoseSample


def _digest(path: Path) -> str:
    if path.is_dir():
        return "".join(_digest(p) for p in sorted(path.rglob("*")) if p.is_file())
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_error(capsys: pytest.CaptureFixture[str], argv: list[str], *expect: str) -> str:
    """Run the CLI: exit 1, exactly one stderr line, no traceback; each ``expect`` in it."""
    capsys.readouterr()
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("logproc: error: "), err
    for text in expect:
        assert text in err[0], err[0]
    return err[0]


def _tum(path: Path, n: int = 4) -> Path:
    write_tum(path, [PoseSample(T0 + i * DT, T0 + i * DT, "map", "camera", pose(i)) for i in range(n)])
    return path


# -- 1. an output that is one of the inputs is refused before any work ----------------------


@pytest.fixture
def inputs(make_recording: Callable[..., Spec], tmp_path: Path) -> dict[str, Path]:
    rec = make_recording("mcap-ros2", n=3).path
    link = tmp_path / "alias.mcap"
    link.symlink_to(rec)
    images = tmp_path / "imgs"
    images.mkdir()
    for i in range(2):
        cv2.imwrite(str(images / f"f{i:03d}.png"), image(i)[:, :, ::-1])
    calib = tmp_path / "cam.yaml"
    write_calibration(calib, CAM)
    map_dir = tmp_path / "map"
    map_dir.mkdir()
    (map_dir / "map.json").write_text("{}")
    return {
        "rec": rec,
        "link": link,
        "est": _tum(tmp_path / "est.tum"),
        "gt": _tum(tmp_path / "gt.tum"),
        "images": images,
        "calib": calib,
        "map": map_dir,
    }


_SAME_FILE_CASES = {
    "localize -o mission": lambda p: ["localize", p["rec"], "--map", p["map"], "-o", p["rec"]],
    "localize -o map file": lambda p: ["localize", p["rec"], "--map", p["map"], "-o", p["map"] / "map.json"],
    "localize --rrd mission": lambda p: ["localize", p["rec"], "--map", p["map"], "-o", p["map"].parent / "o.mcap", "--rrd", p["rec"]],
    "export -o recording": lambda p: ["export", p["rec"], "-o", p["rec"]],
    "export -o link to it": lambda p: ["export", p["rec"], "-o", p["link"]],
    "eval --json EST": lambda p: ["eval", p["est"], "--gt", p["gt"], "--json", p["est"]],
    "eval --markdown GT": lambda p: ["eval", p["est"], "--gt", p["gt"], "--markdown", p["gt"]],
    "view --rrd GT": lambda p: ["view", p["rec"], "--gt", p["gt"], "--rrd", p["gt"]],
    "import-images -o an image": lambda p: ["import-images", p["images"], "--intrinsics", p["calib"], "-o", p["images"] / "f000.png"],
    "import-images -o the intrinsics": lambda p: ["import-images", p["images"], "--intrinsics", p["calib"], "-o", p["calib"]],
    "import-images bag2 -o the folder's parent": lambda p: ["import-images", p["images"], "--intrinsics", p["calib"], "--format", "bag2", "-o", p["images"].parent],
    "enhance -o recording": lambda p: ["enhance", p["rec"], "--method", "clahe", "-o", p["link"]],
    "features -o recording": lambda p: ["features", p["rec"], "-o", p["rec"]],
    "match --json recording": lambda p: ["match", p["rec"], "--json", p["rec"]],
    "map -o recording": lambda p: ["map", p["rec"], "-o", p["rec"]],
    "map --rrd recording": lambda p: ["map", p["rec"], "-o", p["map"].parent / "m2", "--rrd", p["link"]],
    "enhancer train -o recording": lambda p: ["enhancer", "train", p["rec"], "-o", p["rec"]],
    "run --rrd mission": lambda p: ["run", "--map-recording", p["rec"], "--mission", p["rec"], "-o", p["map"].parent / "w", "--rrd", p["rec"]],
}


@pytest.mark.parametrize("case", sorted(_SAME_FILE_CASES))
def test_an_output_that_is_an_input_is_refused(
    case: str, inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = _digest(tmp_path)
    argv = [str(a) for a in _SAME_FILE_CASES[case](inputs)]
    line = _one_error(capsys, argv, "the output")
    assert "input" in line or "folder is a file" in line
    assert _digest(tmp_path) == before
    assert inputs["link"].is_symlink()


# -- 2. devices, pipes and links are never replaced -----------------------------------------


def test_export_into_a_fifo_writes_it(
    make_recording: Callable[..., Spec], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import threading

    rec = make_recording("mcap-ros2", n=3).path
    fifo = tmp_path / "poses.fifo"
    os.mkfifo(fifo)
    got: list[bytes] = []

    def reader() -> None:
        with fifo.open("rb") as f:
            got.append(f.read())

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    assert main(["export", str(rec), "-o", str(fifo), "-q"]) == 0
    thread.join(10)
    assert fifo.is_fifo()
    assert len(got[0].decode().splitlines()) == 3


def test_export_through_a_symlink_replaces_its_target(
    make_recording: Callable[..., Spec], tmp_path: Path
) -> None:
    rec = make_recording("mcap-ros2", n=3).path
    real = tmp_path / "real.tum"
    real.write_text("old\n")
    link = tmp_path / "poses.tum"
    link.symlink_to(real)
    assert main(["export", str(rec), "-o", str(link), "-q"]) == 0
    assert link.is_symlink() and len(real.read_text().splitlines()) == 3
