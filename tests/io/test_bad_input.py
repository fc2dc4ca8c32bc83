"""Bad input: each case is a RecordingError (or a counted warning), and from the CLI one line + exit 1."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from io_fixtures import CAM, DT, T0, Spec, image

from logproc.cli import main
from logproc.errors import RecordingError
from logproc.io import RecordingWriter, open_recording


def _cli_error(capsys: pytest.CaptureFixture[str], argv: list[str], *expect: str) -> str:
    """Run the CLI: exit 1, exactly one stderr line naming the problem, no traceback."""
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("logproc: error: ")
    assert "Traceback" not in err[0]
    for text in expect:
        assert text in err[0], err[0]
    return err[0]


def _many_chunks(path: Path, n: int = 30, compression: str = "zstd") -> None:
    with RecordingWriter(path, "mcap-ros2", compression=compression, chunk_size=20_000) as w:  # type: ignore[arg-type]
        for i in range(n):
            t = T0 + i * DT
            w.write_camera_info("/cam/camera_info", t, t, CAM, "camera")
            w.write_image("/cam/image", t, t, image(i), "camera", encoding="png")


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_truncated_mcap_reads_what_is_readable(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], compression: str
) -> None:
    full = tmp_path / "full.mcap"
    _many_chunks(full, compression=compression)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with open_recording(cut) as rec:
        report = rec.report()
        assert report.truncated
        frames = list(rec.frames())
        topics = {t.name: t.count for t in rec.topics()}
    total = 60  # 30 frames + 30 camera infos
    assert 10 <= len(frames) <= 22
    assert topics["/cam/image"] == len(frames)
    assert report.recovered_messages == sum(topics.values())
    assert report.lost_messages >= 1
    # What was read plus the estimate of what was lost in the cut chunk, against the truth.
    assert report.recovered_messages + report.lost_messages <= total
    assert [f.stamp_ns for f in frames] == [T0 + i * DT for i in range(len(frames))]
    (warning,) = [w for w in report.warnings() if "truncated" in w]
    assert f"read {report.recovered_messages} messages" in warning and "lost" in warning
    assert main(["info", str(cut)]) == 0
    err = capsys.readouterr().err
    assert "logproc: warning:" in err and "truncated recording" in err and str(cut) in err


def test_truncated_before_any_message(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    full = tmp_path / "full.mcap"
    _many_chunks(full, n=2)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:40])
    with pytest.raises(RecordingError, match="truncated before the first complete message"):
        open_recording(cut)
    _cli_error(capsys, ["info", str(cut)], str(cut), "truncated")


def test_corrupt_chunk_in_an_indexed_file_is_counted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    full = tmp_path / "full.mcap"
    _many_chunks(full, compression="none")
    data = bytearray(full.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 200] = b"\x00" * 200  # inside a chunk: its CRC no longer matches
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with open_recording(bad, validate_crcs=True) as rec:
        frames = list(rec.frames())
        report = rec.report()
    assert report.corrupt_chunks >= 1
    assert report.lost_messages >= 1
    assert len(frames) + report.lost_messages // 2 <= 30
    assert any("corrupt chunk" in w for w in report.warnings())
    with open_recording(bad) as rec:  # without CRC checks: read on, damage shows as bad frames
        assert len(list(rec.frames())) <= 30
    assert main(["info", str(bad), "--check", "-q"]) == 0  # --check validates the CRCs
    assert "corrupt chunk(s)" in capsys.readouterr().err


def test_corrupt_image_payload_is_skipped_and_counted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, "mcap-ros2") as w:
        for i in range(5):
            t = T0 + i * DT
            w.write_camera_info("/cam/camera_info", t, t, CAM, "camera")
            if i == 2:
                w.write_compressed_image(
                    "/cam/image", t, t, b"\xff\xd8\xff\xe0garbage" * 10, "jpeg", "camera"
                )
            else:
                w.write_image("/cam/image", t, t, image(i), "camera", encoding="jpeg")
    with open_recording(path) as rec:
        frames = list(rec.frames())
        report = rec.report()
    assert [f.stamp_ns for f in frames] == [T0 + i * DT for i in (0, 1, 3, 4)]
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert report.corrupt_frames == 1
    assert report.warnings() == ["1 corrupt image payload(s) skipped"]
    assert main(["info", str(path), "--check", "-q"]) == 0
    out = capsys.readouterr()
    assert "decoded:     4 frames" in out.out
    assert "1 corrupt image payload(s) skipped" in out.err


def test_raw_image_with_wrong_size_is_corrupt(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, "mcap-ros2") as w:
        t = w.types
        for i in range(3):
            ts = T0 + i * DT
            data = np.zeros(48 * 64 if i != 1 else 100, np.uint8)
            w.write_ros(
                "/cam",
                "sensor_msgs/msg/Image",
                t["sensor_msgs/msg/Image"](
                    header=w._header(ts, "camera", "/cam"),
                    height=48,
                    width=64,
                    encoding="mono8",
                    is_bigendian=0,
                    step=64,
                    data=data,
                ),
                ts,
            )
    with open_recording(path) as rec:
        assert len(list(rec.frames())) == 2
        assert rec.report().corrupt_frames == 1


@pytest.mark.parametrize(("kind", "encoding"), [("raw", "32FC1"), ("compressed", "h264")])
def test_unknown_image_encoding(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str, encoding: str
) -> None:
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, "mcap-ros2") as w:
        t = w.types
        hdr = w._header(T0, "camera", "/cam")
        if kind == "raw":
            msg = t["sensor_msgs/msg/Image"](
                header=hdr,
                height=4,
                width=4,
                encoding=encoding,
                is_bigendian=0,
                step=16,
                data=np.zeros(64, np.uint8),
            )
            w.write_ros("/cam", "sensor_msgs/msg/Image", msg, T0)
        else:
            msg = t["sensor_msgs/msg/CompressedImage"](
                header=hdr, format=encoding, data=np.zeros(64, np.uint8)
            )
            w.write_ros("/cam", "sensor_msgs/msg/CompressedImage", msg, T0)
    with open_recording(path) as rec, pytest.raises(RecordingError, match=encoding):
        list(rec.frames())
    _cli_error(capsys, ["info", str(path), "--check", "-q"], str(path), encoding, "/cam")


def test_topic_that_is_not_there(
    make_recording: Callable[..., Spec], capsys: pytest.CaptureFixture[str]
) -> None:
    spec = make_recording("mcap-ros2", n=2)
    with pytest.raises(
        RecordingError, match=r"topic /nope is not in the recording \(camera topics: /cam/image\)"
    ):
        open_recording(spec.path, camera_topic="/nope")
    with pytest.raises(RecordingError, match="/imu is sensor_msgs/msg/Imu, not a camera type"):
        open_recording(spec.path, camera_topic="/imu")
    _cli_error(
        capsys,
        ["info", str(spec.path), "--camera-topic", "/nope"],
        str(spec.path),
        "/cam/image",
        "--camera-topic",
    )


def test_several_candidates_name_the_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "two.mcap"
    with RecordingWriter(path, "mcap-ros2") as w:
        for topic in ("/left/image", "/right/image"):
            w.write_image(topic, T0, T0, image(0), "camera", encoding="png")
    with open_recording(path) as rec:
        assert rec.detected().camera is None
        assert rec.detected().camera_candidates == ["/left/image", "/right/image"]
        with pytest.raises(
            RecordingError, match="several camera topics: /left/image, /right/image"
        ) as e:
            list(rec.frames())
    assert "choose one with camera_topic= / --camera-topic" in e.value.one_line()
    assert main(["info", str(path), "--check", "-q"]) == 0  # checks both (test_info_check.py)
    with open_recording(path, camera_topic="/right/image") as rec:
        assert len(list(rec.frames())) == 1


def test_no_intrinsics_says_how_to_give_them(
    make_recording: Callable[..., Spec], capsys: pytest.CaptureFixture[str]
) -> None:
    spec = make_recording("bag1", n=2, camera_info=False)
    with open_recording(spec.path) as rec:
        with pytest.raises(RecordingError) as info:
            rec.camera()
        assert all(f.camera is None for f in rec.frames())  # frames still read
    line = info.value.one_line()
    assert str(spec.path) in line and "no intrinsics" in line
    assert (
        "--calibration FILE" in line
        and "ROS camera_info format" in line
        and "--camera-info-topic" in line
    )
    assert main(["info", str(spec.path)]) == 0
    assert "intrinsics:  none (no intrinsics found" in capsys.readouterr().out


def test_bad_calibration_file(
    make_recording: Callable[..., Spec], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = make_recording("mcap-ros2", n=1)
    bad = tmp_path / "cal.yaml"
    bad.write_text("image_width: 64\nimage_height: 48\ncamera_matrix: {data: [1, 2]}\n")
    with (
        open_recording(spec.path, calibration_file=bad) as rec,
        pytest.raises(RecordingError, match="camera_matrix needs 9 values"),
    ):
        rec.camera()
    bad.write_text(": : :\n  - [")
    _cli_error(
        capsys, ["info", str(spec.path), "--calibration", str(bad)], str(bad), "not valid YAML"
    )


def _out_of_order(path: Path) -> None:
    stamps = [0, 1, 1, 0.5, 3]  # header stamps (x DT); log_times increase
    with RecordingWriter(path, "mcap-ros2") as w:
        for i, s in enumerate(stamps):
            w.write_image(
                "/cam", T0 + round(s * DT), T0 + i * DT, image(i), "camera", encoding="png"
            )


def test_out_of_order_and_duplicate_stamps(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "r.mcap"
    _out_of_order(path)
    with open_recording(path) as rec:
        frames = list(rec.frames())
        report = rec.report()
    assert [f.stamp_ns - T0 for f in frames] == [0, DT, DT // 2, 3 * DT]  # duplicate skipped
    assert report.duplicate_stamps == {"/cam": 1}
    assert report.out_of_order_stamps == {"/cam": 1}
    assert "/cam: 1 message(s) with a duplicate header stamp skipped" in report.warnings()
    with (
        open_recording(path, strict_stamps=True) as rec,
        pytest.raises(RecordingError, match="duplicate header stamp"),
    ):
        list(rec.frames())
    _cli_error(
        capsys,
        ["info", str(path), "--check", "--strict-stamps", "-q"],
        str(path),
        "duplicate header stamp",
    )


@pytest.mark.parametrize(
    ("fmt", "name"), [("mcap-ros2", "e.mcap"), ("bag1", "e.bag"), ("bag2", "e")]
)
def test_empty_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str, name: str
) -> None:
    path = tmp_path / name
    with RecordingWriter(path, fmt):  # type: ignore[arg-type]
        pass
    with pytest.raises(RecordingError, match="empty recording"):
        open_recording(path)
    _cli_error(capsys, ["info", str(path)], str(path), "empty recording")


@pytest.mark.parametrize("case", ["text", "random", "zero", "missing", "plain_dir", "sqlite_other"])
def test_not_a_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    path = tmp_path / "thing"
    if case == "text":
        path.write_text("hello, world\n")
    elif case == "random":
        path.write_bytes(np.random.default_rng(0).bytes(4096))
    elif case == "zero":
        path.write_bytes(b"")
    elif case == "plain_dir":
        path.mkdir()
        (path / "notes.txt").write_text("x")
    elif case == "sqlite_other":
        import sqlite3

        con = sqlite3.connect(path)
        con.execute("create table t (x int)")
        con.commit()
        con.close()
    with pytest.raises(RecordingError):
        open_recording(path)
    _cli_error(capsys, ["info", str(path)], str(path))


def test_mcap_with_bad_magic_after_header(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + b"\x01" * 5)
    _cli_error(capsys, ["info", str(path)], str(path))


def test_inputs_are_never_modified(make_recording: Callable[..., Spec], tmp_path: Path) -> None:
    spec = make_recording("mcap-ros2", n=3)
    before = spec.path.read_bytes()
    assert main(["info", str(spec.path), "--check", "-q"]) == 0
    assert main(["export", str(spec.path), "-o", str(tmp_path / "p.tum"), "-q"]) == 0
    assert spec.path.read_bytes() == before
