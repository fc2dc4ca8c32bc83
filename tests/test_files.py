"""logproc.files: atomic outputs that never replace a device, a pipe or a link; outputs that
are inputs refused; OSError described in one line."""

from __future__ import annotations

import errno
import os
import threading
from pathlib import Path

import pytest

from logproc import files
from logproc.errors import MapError, WriterError


def _read_fifo(path: Path, out: list[bytes]) -> threading.Thread:
    def reader() -> None:
        with path.open("rb") as f:
            out.append(f.read())

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    return thread


def test_atomic_output_writes_a_fifo_directly(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    thread = _read_fifo(fifo, got)
    files.write_atomic(fifo, b"hello")
    thread.join(10)
    assert got == [b"hello"]
    assert fifo.is_fifo()  # not replaced by a regular file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]  # no temp file left


def test_install_copies_into_a_fifo(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    tmp = tmp_path / "part"
    tmp.write_bytes(b"x" * 5000)
    got: list[bytes] = []
    thread = _read_fifo(fifo, got)
    files.install(tmp, fifo)
    thread.join(10)
    assert got == [b"x" * 5000]
    assert fifo.is_fifo() and not tmp.exists()


def test_atomic_output_through_a_symlink_keeps_the_link(tmp_path: Path) -> None:
    real = tmp_path / "data" / "real.txt"
    real.parent.mkdir()
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    files.write_atomic(link, "new")
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_text() == "new"
    assert sorted(p.name for p in real.parent.iterdir()) == ["real.txt"]


def test_atomic_output_refuses_a_folder_and_leaves_it(tmp_path: Path) -> None:
    folder = tmp_path / "d"
    folder.mkdir()
    (folder / "keep").write_text("k")
    with pytest.raises(IsADirectoryError):
        files.write_atomic(folder, "x")
    assert (folder / "keep").read_text() == "k"


def test_atomic_output_failure_leaves_the_target(tmp_path: Path) -> None:
    target = tmp_path / "t.txt"
    target.write_text("before")
    with pytest.raises(RuntimeError), files.atomic_output(target) as handle:
        handle.write(b"partial")
        raise RuntimeError("boom")
    assert target.read_text() == "before"
    assert [p.name for p in tmp_path.iterdir()] == ["t.txt"]


def test_recording_writer_refuses_a_fifo_and_a_folder(tmp_path: Path) -> None:
    from logproc.io import RecordingWriter

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(WriterError, match="not a regular file"):
        RecordingWriter(fifo, "mcap-ros2")
    assert fifo.is_fifo()
    folder = tmp_path / "folder"
    folder.mkdir()
    (folder / "mine.txt").write_text("keep")
    for fmt in ("mcap-ros2", "bag2"):
        with pytest.raises(WriterError, match="is a folder"):
            RecordingWriter(folder, fmt)  # type: ignore[arg-type]
    assert (folder / "mine.txt").read_text() == "keep"


def test_recording_writer_through_a_symlink(tmp_path: Path) -> None:
    from logproc.io import RecordingWriter, open_recording

    real = tmp_path / "real.mcap"
    real.write_bytes(b"old")
    link = tmp_path / "link.mcap"
    link.symlink_to(real)
    with RecordingWriter(link, "mcap-ros2") as w:
        w.write_metadata("x", {"a": "b"})
    assert link.is_symlink()
    assert real.read_bytes()[:8] == b"\x89MCAP0\r\n"
    with pytest.raises(Exception, match="no messages"):
        open_recording(link)


def test_check_outputs(tmp_path: Path) -> None:
    rec = tmp_path / "rec.mcap"
    rec.write_bytes(b"r")
    link = tmp_path / "alias.mcap"
    link.symlink_to(rec)
    hard = tmp_path / "hard.mcap"
    os.link(rec, hard)
    folder = tmp_path / "map"
    folder.mkdir()
    (folder / "map.json").write_text("{}")
    files.check_outputs([rec, folder], files=[tmp_path / "out.mcap", folder / "new.mcap"])
    files.check_outputs([rec], folders=[tmp_path / "newdir"])
    for out in (rec, link, hard, tmp_path / "." / "rec.mcap"):
        with pytest.raises(WriterError, match="the output would overwrite the input"):
            files.check_outputs([rec], files=[out])
    with pytest.raises(WriterError, match="overwrite a file of the input"):
        files.check_outputs([folder], files=[folder / "map.json"])
    with pytest.raises(WriterError, match="folder holding the input"):
        files.check_outputs([folder / "map.json"], files=[folder])
    with pytest.raises(MapError, match="output folder is the input"):
        files.check_outputs([rec], folders=[link], error=MapError)
    with pytest.raises(WriterError, match="output folder is a file") as info:
        files.check_outputs([], folders=[rec])
    assert info.value.path == str(rec)


def test_describe_os_error() -> None:
    plain = PermissionError(errno.EACCES, "Permission denied", "/ro/x")
    assert files.describe_os_error(plain) == ("/ro/x", "Permission denied")
    h5 = OSError(
        errno.ENOSPC,
        "Can't write data (file write failed: time = x, filename = '/d/features.h5', "
        "file descriptor = 5, errno = 28, error message = 'No space left on device')",
    )
    assert files.describe_os_error(h5) == ("/d/features.h5", "Can't write data (No space left on device)")
    lock = BlockingIOError(
        11,
        "Unable to synchronously open file (unable to lock file, errno = 11, error message = "
        "'Resource temporarily unavailable')",
    )
    assert files.lock_held(lock) and not files.lock_held(plain)
    assert files.describe_os_error(lock)[1] == "the file is locked by another process"
