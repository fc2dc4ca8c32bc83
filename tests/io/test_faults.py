"""Fault injection: every bad input and fault of issue 19 is refused before any work, counted
as a loss, or a one-line error naming the file; never a traceback, a hang or a lost input.

Fixtures are written by the tests (logproc's own writer, see io_fixtures.py)."""

from __future__ import annotations

import hashlib
import os
import struct
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from io_fixtures import CAM, DT, T0, Spec, image, pose

from logproc.cli import main
from logproc.io import RecordingWriter, faults, open_recording, write_calibration, write_tum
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
    est = _tum(tmp_path / "est.tum")
    # --json takes FILE.json only: a .json name that links to an input is the way to hit one
    (tmp_path / "est_alias.json").symlink_to(est)
    (tmp_path / "rec_alias.json").symlink_to(rec)
    return {
        "rec": rec,
        "link": link,
        "est_json": tmp_path / "est_alias.json",
        "rec_json": tmp_path / "rec_alias.json",
        "est": est,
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
    "eval --json EST": lambda p: ["eval", p["est"], "--gt", p["gt"], "--json", p["est_json"]],
    "eval --markdown GT": lambda p: ["eval", p["est"], "--gt", p["gt"], "--markdown", p["gt"]],
    "view --rrd GT": lambda p: ["view", p["rec"], "--gt", p["gt"], "--rrd", p["gt"]],
    "import-images -o an image": lambda p: ["import-images", p["images"], "--intrinsics", p["calib"], "-o", p["images"] / "f000.png"],
    "import-images -o the intrinsics": lambda p: ["import-images", p["images"], "--intrinsics", p["calib"], "-o", p["calib"]],
    "import-images bag2 -o the folder's parent": lambda p: ["import-images", p["images"], "--intrinsics", p["calib"], "--format", "bag2", "-o", p["images"].parent],
    "enhance -o recording": lambda p: ["enhance", p["rec"], "--method", "clahe", "-o", p["link"]],
    "features -o recording": lambda p: ["features", p["rec"], "-o", p["rec"]],
    "match --json recording": lambda p: ["match", p["rec"], "--json", p["rec_json"]],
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


# -- 4/5. every dropped frame is counted, with its stamps and why ----------------------------


@pytest.mark.parametrize("fmt", ["mcap-ros2", "mcap-protobuf", "bag1", "bag2"])
def test_dropped_frames_are_listed_with_stamps_and_reasons(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / {"bag1": "rec.bag", "bag2": "rec"}.get(fmt, "rec.mcap")
    faults.write_seed(path, fmt, faults={1: "corrupt", 2: "empty", 4: "dup", 5: "zero"})
    with open_recording(path) as rec:
        frames = list(rec.frames())
        report = rec.report()
    assert [f.stamp_ns for f in frames] == [faults.T0, faults.T0 + 3 * faults.DT, 0]
    by_reason = {d.reason.split(":")[0]: d for d in report.dropped}
    assert sorted(by_reason) == ["corrupt image payload", "duplicate header stamp"]
    assert report.frames_dropped() == 3 and report.has_losses()
    assert len(frames) + report.frames_dropped() == 6
    dup = by_reason["duplicate header stamp"]
    assert (dup.stamp_ns, dup.log_time_ns) == (faults.T0 + 3 * faults.DT, faults.T0 + 4 * faults.DT)
    corrupt = sorted(d.log_time_ns or 0 for d in report.dropped if d.reason.startswith("corrupt"))
    assert corrupt == [faults.T0 + faults.DT, faults.T0 + 2 * faults.DT]
    warnings = report.warnings()
    assert "2 corrupt image payload(s) skipped" in warnings
    assert "/cam/image: 1 message(s) with a zero header stamp (kept)" in warnings


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of each chunk record of an MCAP file."""
    out, off = [], 8
    while off + 9 <= len(data) - 8:
        op, length = struct.unpack_from("<BQ", data, off)
        if op == 0x06:
            out.append((off, 9 + length))
        off += 9 + length
    return out


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_a_damaged_chunk_is_a_counted_loss(tmp_path: Path, compression: str) -> None:
    clean = tmp_path / "clean.mcap"
    faults.write_seed(clean, "mcap-ros2", n=6, compression=compression, chunk_size=12_000)
    with open_recording(clean) as rec:
        images = {f.log_time_ns: f.image for f in rec.frames()}
    data = bytearray(clean.read_bytes())
    chunks = _chunks(bytes(data))
    assert len(chunks) >= 3
    off, length = chunks[1]
    data[off + length - 300] ^= 0x10  # inside the records (zstd: the compressed stream)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with open_recording(bad) as rec:
        frames = list(rec.frames())
        report = rec.report()
    assert report.corrupt_chunks == 1 and report.lost_messages >= 1
    lost = [d for d in report.dropped if d.reason == "lost with a corrupt chunk"]
    assert lost and all(d.log_time_ns in images for d in lost)
    assert len(frames) + report.frames_dropped() == 6
    for f in frames:  # what is read is what was written: nothing decoded from damaged bytes
        assert np.array_equal(f.image, images[f.log_time_ns])
    assert any("corrupt chunk" in w for w in report.warnings())
    if compression == "none":
        assert report.crc_errors == 1  # only the CRC sees a flip in uncompressed records


def test_without_crc_checks_a_flip_decodes_as_a_wrong_image(tmp_path: Path) -> None:
    clean = tmp_path / "clean.mcap"
    faults.write_seed(clean, "mcap-ros2", compression="none", chunk_size=12_000)
    data = bytearray(clean.read_bytes())
    off, length = _chunks(bytes(data))[1]
    data[off + length - 300] ^= 0x10
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with open_recording(bad, validate_crcs=False) as rec:
        assert rec.report().crc_errors == 0
        list(rec.frames())
    with open_recording(bad) as rec:
        list(rec.frames())
        assert rec.report().crc_errors == 1


@pytest.mark.parametrize("where", [20, 0])  # inside its first record; that record's opcode
def test_a_damaged_summary_is_read_by_a_scan(tmp_path: Path, where: int) -> None:
    clean = tmp_path / "clean.mcap"
    faults.write_seed(clean, "mcap-ros2", chunk_size=12_000)
    data = bytearray(clean.read_bytes())
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)
    data[summary_start + where] ^= 0x70
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with open_recording(bad) as rec:
        assert len(list(rec.frames())) == 6
        report = rec.report()
    assert report.summary_damaged and not report.frames_dropped() and not report.has_losses()
    assert "the summary section fails its CRC: read by a linear scan instead" in report.warnings()


def test_every_chunk_damaged_names_the_cause(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    clean = tmp_path / "clean.mcap"
    faults.write_seed(clean, "mcap-ros2", compression="none", chunk_size=12_000)
    data = bytearray(clean.read_bytes())
    for off, length in _chunks(bytes(data)):
        data[off + length - 100] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    line = _one_error(capsys, ["info", str(bad), "--check", "-q"], str(bad), "no frame could be read")
    assert "corrupt chunk" in line and "CRC" in line


def test_a_message_deleted_from_a_db3_is_counted(tmp_path: Path) -> None:
    import sqlite3

    root = tmp_path / "bag"
    faults.write_seed(root, "bag2")
    db = next(root.glob("*.db3"))
    con = sqlite3.connect(db)
    image_topic = con.execute("SELECT id FROM topics WHERE name = '/cam/image'").fetchone()[0]
    imu_topic = con.execute("SELECT id FROM topics WHERE name = '/imu'").fetchone()[0]
    for topic in (image_topic, imu_topic):
        row = con.execute("SELECT id FROM messages WHERE topic_id = ? LIMIT 1 OFFSET 2", (topic,)).fetchone()[0]
        con.execute("DELETE FROM messages WHERE id = ?", (row,))
    con.commit()
    con.close()
    with open_recording(root) as rec:
        assert len(list(rec.frames())) == 5
        assert len(list(rec.imu())) == 11
        report = rec.report()
    assert report.lost_frames == 1 and report.frames_dropped() == 1
    assert report.missing_messages == {"/imu": 1}
    assert "1 camera frame(s) the container lists were never read" in report.warnings()


def test_a_truncated_bag_is_counted_not_raised(tmp_path: Path) -> None:
    clean = tmp_path / "clean.bag"
    faults.write_seed(clean, "bag1")
    data = bytearray(clean.read_bytes())
    for pos in range(len(data) // 3, len(data) // 3 + 40):
        data[pos] = 0xFF  # destroy a record in the middle; the index at the end stays
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    with open_recording(bad) as rec:
        frames = len(list(rec.frames()))
        report = rec.report()
    assert report.has_losses()
    assert frames + report.frames_dropped() == 6 or report.read_errors


# -- 9-11. one line each, naming the file; no traceback, no hang ------------------------------


def test_a_frame_over_the_pixel_limit_is_refused_before_decoding(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "huge.mcap"
    faults.write_seed(path, "mcap-ros2", faults={2: "huge"})
    assert path.stat().st_size < 60_000
    with open_recording(path) as rec, pytest.raises(Exception, match="20000x20000") as info:
        list(rec.frames())
    assert "--max-image-pixels" in str(getattr(info.value, "hint", ""))
    line = _one_error(capsys, ["info", str(path), "--check", "-q"], str(path), "20000x20000", "400.0 megapixels")
    assert "--max-image-pixels" in line
    # Raised, the limit lets the decoder try: the fake payload is then a counted corrupt frame.
    assert main(["info", str(path), "--check", "--max-image-pixels", "500000000", "-q"]) == 0
    assert "1 corrupt image payload(s) skipped" in capsys.readouterr().err


def test_a_fifo_as_input_is_refused_without_hanging(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import signal

    fifo = tmp_path / "rec.mcap"
    os.mkfifo(fifo)
    signal.alarm(20)  # a hang fails the test instead of blocking the suite
    try:
        _one_error(capsys, ["info", str(fifo)], str(fifo), "not a regular file (a FIFO)")
        _one_error(capsys, ["export", str(fifo), "-o", str(tmp_path / "p.tum")], "FIFO")
    finally:
        signal.alarm(0)


def test_pose_and_calibration_files_that_are_not_text(
    make_recording: Callable[..., Spec], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    binary = tmp_path / "gt.tum"
    binary.write_bytes(b"\xff\xfe\x00\x01 not text")
    est = _tum(tmp_path / "est.tum")
    _one_error(capsys, ["eval", str(est), "--gt", str(binary)], str(binary), "not UTF-8")
    _one_error(capsys, ["eval", str(binary), "--gt", str(est)], str(binary), "not UTF-8")
    calib = tmp_path / "cam.yaml"
    calib.write_bytes(b"image_width: \xff\xff\n")
    rec = make_recording("mcap-ros2", n=2).path
    _one_error(capsys, ["info", str(rec), "--calibration", str(calib)], str(calib), "not UTF-8")


def test_an_empty_ground_truth_names_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "gt.tum"
    empty.write_text("")
    _one_error(capsys, ["eval", str(_tum(tmp_path / "est.tum")), "--gt", str(empty)], str(empty), "no poses")


def test_map_output_that_is_a_file(
    make_recording: Callable[..., Spec], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = make_recording("mcap-ros2", n=2).path
    taken = tmp_path / "notes.txt"
    taken.write_text("mine")
    _one_error(capsys, ["map", str(rec), "-o", str(taken)], str(taken), "output folder is a file")
    assert taken.read_text() == "mine"


def test_a_read_only_output_folder_is_one_line(
    make_recording: Callable[..., Spec], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import errno

    rec = make_recording("mcap-ros2", n=2).path
    locked = tmp_path / "ro"
    real_mkdir = Path.mkdir

    def mkdir(self: Path, *args: object, **kwargs: object) -> None:
        if self.is_relative_to(locked):  # what a read-only folder does (the tests run as root)
            raise PermissionError(errno.EACCES, "Permission denied", str(self))
        real_mkdir(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Path, "mkdir", mkdir)
    out = locked / "out.mcap"
    _one_error(capsys, ["localize", str(rec), "--map", str(tmp_path / "map"), "-o", str(out)], str(locked), "Permission denied")


def test_disk_full_in_the_feature_cache_is_one_line(
    make_recording: Callable[..., Spec], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import h5py

    rec = make_recording("mcap-ros2", n=2).path
    out = tmp_path / "feats.h5"

    def full(self: h5py.Group, *args: object, **kwargs: object) -> None:
        raise OSError(
            28,
            f"Can't write data (file write failed: time = x, filename = '{self.file.filename}', "
            "file descriptor = 5, errno = 28, error message = 'No space left on device')",
        )

    monkeypatch.setattr(h5py.Group, "create_dataset", full)
    line = _one_error(capsys, ["features", str(rec), "-o", str(out), "--max-keypoints", "64"], str(out))
    assert "No space left on device" in line


def test_a_cache_another_run_holds_says_so(
    make_recording: Callable[..., Spec], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import subprocess
    import sys

    rec = make_recording("mcap-ros2", n=2).path
    cache = tmp_path / "feats.h5"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import h5py, sys, time\nf = h5py.File(sys.argv[1], 'a')\nprint('held', flush=True)\ntime.sleep(120)", str(cache)],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        line = _one_error(capsys, ["features", str(rec), "-o", str(cache)], str(cache), "another logproc run")
        assert "delete it" not in line and "--overwrite" not in line
    finally:
        holder.kill()
        holder.wait()


def test_quiet_and_debug_before_the_command(
    make_recording: Callable[..., Spec], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = make_recording("mcap-ros2", n=2).path
    out = tmp_path / "p.tum"
    assert main(["export", str(rec), "-o", str(out)]) == 0
    assert "2 poses" in capsys.readouterr().err
    assert main(["--quiet", "export", str(rec), "-o", str(out)]) == 0
    assert capsys.readouterr().err == ""
    assert main(["export", "-q", str(rec), "-o", str(out)]) == 0
    assert capsys.readouterr().err == ""
    from logproc.errors import RecordingError

    with pytest.raises(RecordingError):
        main(["--debug", "export", str(tmp_path / "missing.mcap"), "-o", str(out)])


# -- the pipeline commands say what the reader dropped ----------------------------------------


def _with_faults(src: Path, dst: Path, faulty: dict[int, str], limit: int | None = None) -> int:
    """``src`` rewritten with damaged frames (index -> corrupt / empty / dup); other topics
    copied through. Returns the frames written."""
    from logproc.io.decode import image_fast_path

    written = 0
    with open_recording(src) as rec, RecordingWriter(dst, "mcap-ros2") as w:
        topic = rec.camera_topic()
        last_t: int | None = None
        previous = 0
        for msg in rec.raw_messages():
            ch = msg.channel
            if limit is not None and last_t is not None and written >= limit and msg.log_time_ns > last_t:
                break
            if ch.topic != topic:
                w.write_raw(
                    ch.topic, schema_name=ch.schema_name, schema_encoding=ch.schema_encoding,
                    schema_data=ch.schema_data, message_encoding=ch.message_encoding, data=msg.data,
                    log_time_ns=msg.log_time_ns, publish_time_ns=msg.publish_time_ns,
                )
                continue
            slicer = image_fast_path(ch)
            assert slicer is not None
            stamp, frame_id, fmt, payload = slicer(msg.data)
            kind = faulty.get(written)
            data = bytes(payload)
            if kind == "corrupt":
                data = data[:100] + bytes(len(data) - 100)
            elif kind == "empty":
                data = b""
            w.write_compressed_image(topic, previous if kind == "dup" else stamp, msg.log_time_ns, data, fmt, frame_id)
            previous = stamp
            last_t = msg.log_time_ns
            written += 1
    return written


def test_localize_says_what_the_reader_dropped(
    simulated: object, simulated_map: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recipe = tmp_path / "recipe.toml"
    recipe.write_text(_recipe_text())
    mission = tmp_path / "mission.mcap"
    n = _with_faults(simulated.mission_path, mission, {1: "corrupt", 3: "empty", 5: "dup"}, limit=7)  # type: ignore[attr-defined]
    before = _digest(mission)
    out = tmp_path / "out.mcap"
    argv = ["localize", str(mission), "--map", str(simulated_map.map_dir), "-o", str(out), "--recipe", str(recipe)]  # type: ignore[attr-defined]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert f"logproc: warning: {mission}: 2 corrupt image payload(s) skipped" in captured.err
    assert "1 message(s) with a duplicate header stamp skipped" in captured.err
    summary = captured.out.splitlines()[0]
    assert f"/{n} frames" in summary and "dropped while reading 3" in summary
    assert _digest(mission) == before


def test_quiet_keeps_the_read_warnings_back_and_the_output_counts_them(
    simulated_map: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from logproc.io import read_results
    from logproc.io.recording import open_recording as _open

    mission = tmp_path / "rec.mcap"
    faults.write_seed(mission, "mcap-ros2", faults={2: "corrupt"})
    out = tmp_path / "out.mcap"
    recipe = tmp_path / "recipe.toml"
    recipe.write_text(_recipe_text())
    argv = ["--quiet", "localize", str(mission), "--map", str(simulated_map.map_dir), "-o", str(out), "--recipe", str(recipe)]  # type: ignore[attr-defined]
    assert main(argv) == 0
    assert capsys.readouterr().err == ""
    with _open(out) as rec:
        read = rec.metadata()["logproc.read"]
        decisions = rec.metadata()["logproc.decisions"]
    assert read["frames_dropped"] == "1"
    # the simulated seafloor is flat: default's plane stage is on, for frames left failed
    assert decisions["plane"].startswith("on (auto): the map is flat") and decisions["tracking"].startswith("off:")
    unread = [r for r in read_results(out) if r.stage == "read"]
    assert len(unread) == 1 and unread[0].world_from_cam is None


def test_localize_names_the_file_of_a_1x1_frame(
    simulated_map: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mission = tmp_path / "tiny.mcap"
    with RecordingWriter(mission, "mcap-ros2") as w:
        from logproc.io.images import encode_compressed

        for i in range(3):
            t = T0 + i * DT
            w.write_camera_info("/cam/camera_info", t, t, CAM, "camera")
            w.write_compressed_image("/cam/image", t, t, encode_compressed(image(i)[:1, :1], "jpeg"), "jpeg", "camera")
    recipe = tmp_path / "recipe.toml"
    recipe.write_text(_recipe_text())
    out = tmp_path / "out.mcap"
    _one_error(capsys, ["localize", str(mission), "--map", str(simulated_map.map_dir), "-o", str(out), "--recipe", str(recipe)], str(mission))  # type: ignore[attr-defined]


def _recipe_text() -> str:
    """The session's test recipe (tests/conftest.py) as a file the CLI can load."""
    return (
        'extends = "default"\nname = "test"\n'
        "[features]\nmax_keypoints = 512\nresize_max = 320\n"
        "[map]\nneighbours = 6\ncovisible_pairs = 2\n"
        "[retrieval]\ntop_k = 4\nnum_clusters = 16\n"
        "[global_match]\nmin_inliers = 30\n"
    )


def test_map_says_what_the_reader_dropped(
    simulated: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    recording = tmp_path / "survey.mcap"
    _with_faults(simulated.map_path, recording, {3: "dup", 5: "corrupt"}, limit=8)  # type: ignore[attr-defined]
    recipe = tmp_path / "recipe.toml"
    recipe.write_text(_recipe_text())
    assert main(["map", str(recording), "-o", str(tmp_path / "map"), "--recipe", str(recipe), "-q"]) == 0
    out = capsys.readouterr().out
    assert "(2 frames dropped while reading the recording)" in out.splitlines()[0]


# -- the readers under mutation -------------------------------------------------------------


def test_fuzz_the_readers(tmp_path: Path) -> None:
    """A few hundred mutated recordings of every container: no traceback, no hang, no silent
    loss, inputs untouched (the benchmark runs the same on >= 10,000)."""
    seeds = faults.make_seeds(tmp_path / "seeds")
    cases = list(faults.tasks(300, seed=19))
    outcomes = faults.Pool(seeds, tmp_path, workers=2, timeout_s=30.0).run(cases)
    assert len(outcomes) == len(cases)
    bad = [o for o in outcomes if o.kind in faults.BAD_KINDS]
    assert not bad, [(o.seed, o.operator, o.label, o.kind, o.detail) for o in bad[:5]]
    kinds = {o.kind for o in outcomes}
    assert {"ok", "error", "loss"} <= kinds
    assert {o.seed for o in outcomes} == set(faults.SEEDS)


def test_import_images_with_an_empty_or_huge_image(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "imgs"
    folder.mkdir()
    calib = tmp_path / "cam.yaml"
    write_calibration(calib, CAM)
    (folder / "a.png").write_bytes(b"")
    argv = ["import-images", str(folder), "--intrinsics", str(calib), "-o", str(tmp_path / "o.mcap")]
    _one_error(capsys, argv, str(folder / "a.png"), "empty image file")
    (folder / "a.png").write_bytes(faults._huge_png_header())
    _one_error(capsys, argv, str(folder / "a.png"), "20000x20000")
    assert not (tmp_path / "o.mcap").exists()


@pytest.mark.parametrize("compression", ["none", "lz4"])
def test_bytes_inserted_between_records_never_lose_frames_silently(
    tmp_path: Path, compression: str
) -> None:
    """Inserted bytes shift every record after them, so the summary no longer matches and the
    file is read by a linear scan, which must not take them for the end of the data."""
    clean = tmp_path / "clean.mcap"
    faults.write_seed(clean, "mcap-ros2", compression=compression, chunk_size=12_000)
    seed = faults.read_counts(clean)
    assert isinstance(seed, faults.Counts)
    data = clean.read_bytes()
    fake_data_end = b"\x0f" + struct.pack("<Q", 4) + bytes(4)
    bad = tmp_path / "bad.mcap"
    for off, _length in _chunks(data)[1:]:
        bad.write_bytes(data[:off] + fake_data_end + data[off:])
        got = faults.read_counts(bad)
        kind, detail = faults.judge(seed, got)
        assert kind == "loss", (off, kind, detail)
        assert isinstance(got, faults.Counts)
        assert got.frames + got.imu + got.poses < seed.frames + seed.imu + seed.poses


def test_bad_pose_samples_are_counted(tmp_path: Path) -> None:
    """A NaN or zero quaternion or an infinite position is not a pose: it is skipped and
    counted, never interpolated over in silence."""
    rec_path = tmp_path / "poses.mcap"
    bad = {1: ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]), 3: ([0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0]),
           4: ([np.inf, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])}
    with RecordingWriter(rec_path, "mcap-ros2") as w:
        t = w.types
        for i in range(6):
            xyz, q = bad.get(i, ([0.1 * i, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]))
            sec, nanosec = divmod(T0 + i * DT, 1_000_000_000)
            msg = t["geometry_msgs/msg/PoseStamped"](
                header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id="map"),
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
                    orientation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            )
            w.write_ros("/pose", "geometry_msgs/msg/PoseStamped", msg, T0 + i * DT)
    before = _digest(rec_path)
    with open_recording(rec_path) as rec:
        samples = list(rec.poses())
        report = rec.report()
    assert [round(float(s.parent_from_child.translation[0]), 3) for s in samples] == [0.0, 0.2, 0.5]
    assert report.corrupt_messages == 3 and report.has_losses()
    assert any("3 undecodable message(s) skipped" in w for w in report.warnings())
    assert _digest(rec_path) == before
