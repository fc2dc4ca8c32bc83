"""The io commands: ``logproc info``, ``logproc import-images``, ``logproc export``."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from io_fixtures import CAM, DT, T0, Spec, image, pose

from logproc.cli import main
from logproc.geometry import sec_text_from_ns, translation_error
from logproc.io import open_recording, read_tum, write_calibration, write_tum
from logproc.records import PoseSample


def test_info_text(make_recording: Callable[..., Spec], capsys: pytest.CaptureFixture[str]) -> None:
    spec = make_recording("mcap-ros2", n=4)
    assert main(["info", str(spec.path)]) == 0
    out = capsys.readouterr().out
    assert "container: MCAP (profile ros2" in out
    assert "messages:  28" in out  # 4 frames + 4 infos + 16 imu + 4 poses
    lines = {line.split()[0]: line for line in out.splitlines() if line.startswith("  /")}
    assert "sensor_msgs/msg/CompressedImage" in lines["/cam/image"]
    assert "4 msgs" in lines["/cam/image"] and "10.00 Hz" in lines["/cam/image"]
    assert "16 msgs" in lines["/imu"] and "40.00 Hz" in lines["/imu"]
    assert "camera:      /cam/image (png)" in out
    assert "camera info: /cam/camera_info" in out
    assert "poses:       /gt/pose" in out
    assert "intrinsics:  64x48 fx=50 fy=51 cx=31.5 cy=23.5 plumb_bob 0.1 -0.01 0.001 0.002 0" in out


def test_info_json(make_recording: Callable[..., Spec], capsys: pytest.CaptureFixture[str]) -> None:
    spec = make_recording("bag2", n=3)
    assert main(["info", str(spec.path), "--json", "--check", "-q"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["container"] == "bag2"
    assert {t["name"]: t["count"] for t in s["topics"]}["/imu"] == 12
    assert s["detected"]["camera"] == "/cam/image"
    assert s["intrinsics"]["fx"] == CAM.fx
    assert s["decoded_frames"] == 3
    assert s["duration_s"] == pytest.approx(0.275)


def test_info_time_range(
    make_recording: Callable[..., Spec], capsys: pytest.CaptureFixture[str]
) -> None:
    spec = make_recording("mcap-ros2", n=10, imu=False)
    start, end = sec_text_from_ns(T0 + 2 * DT), sec_text_from_ns(T0 + 5 * DT)
    assert (
        main(["info", str(spec.path), "--json", "--check", "-q", "--time-range", start, end]) == 0
    )
    assert json.loads(capsys.readouterr().out)["decoded_frames"] == 3


def test_import_images(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(4):
        ext = ".png" if i % 2 else ".jpg"
        cv2.imwrite(str(folder / f"frame_{i:04d}{ext}"), image(i)[:, :, ::-1])
    (folder / "notes.txt").write_text("not an image")
    calib = tmp_path / "cam.yaml"
    write_calibration(calib, CAM)
    poses = [PoseSample(T0 + i * DT, T0 + i * DT, "map", "camera", pose(i)) for i in range(4)]
    write_tum(tmp_path / "gt.tum", poses)
    out = tmp_path / "rec.mcap"
    argv = [
        "import-images",
        str(folder),
        "--intrinsics",
        str(calib),
        "--poses",
        str(tmp_path / "gt.tum"),
        "-o",
        str(out),
        "-q",
    ]
    assert main(argv) == 0
    png_bytes = (folder / "frame_0001.png").read_bytes()
    with open_recording(out) as rec:
        assert rec.detected().camera == "/camera/image/compressed"
        assert rec.camera() == CAM
        frames = list(rec.frames())
        gt = list(rec.poses())
        raw = [m.data for m in rec.raw_messages(["/camera/image/compressed"])]
    assert [f.stamp_ns for f in frames] == [p.stamp_ns for p in poses]  # times from the TUM file
    np.testing.assert_array_equal(frames[1].image, image(1))  # PNG kept as it was
    assert png_bytes in raw[1]  # the file's bytes, not re-encoded
    assert np.abs(frames[0].image.astype(int) - image(0).astype(int)).mean() < 4  # JPEG
    assert all(
        translation_error(g.parent_from_child, p.parent_from_child) < 1e-9
        for g, p in zip(gt, poses, strict=True)
    )
    # export gives back the TUM file's poses
    assert (
        main(["export", str(out), "--format", "tum", "-o", str(tmp_path / "back.tum"), "-q"]) == 0
    )
    back = read_tum(tmp_path / "back.tum")
    assert [b.stamp_ns for b in back] == [p.stamp_ns for p in poses]


def test_import_images_times_from_names_and_rate(tmp_path: Path) -> None:
    folder = tmp_path / "euroc"
    folder.mkdir()
    stamps = [1403636579763555584 + i * 50_000_000 for i in range(3)]
    for i, s in enumerate(stamps):
        cv2.imwrite(str(folder / f"{s}.png"), image(i)[:, :, 0])
    calib = tmp_path / "cam.yaml"
    write_calibration(calib, CAM)
    out = tmp_path / "r.bag"
    assert (
        main(
            [
                "import-images",
                str(folder),
                "--intrinsics",
                str(calib),
                "-o",
                str(out),
                "--format",
                "bag1",
                "-q",
            ]
        )
        == 0
    )
    with open_recording(out) as rec:
        frames = list(rec.frames())
    assert [f.stamp_ns for f in frames] == stamps
    assert frames[0].image.ndim == 2  # mono PNG stays mono
    plain = tmp_path / "plain"
    plain.mkdir()
    for i in range(3):
        cv2.imwrite(str(plain / f"img{i}.png"), image(i)[:, :, ::-1])
    out2 = tmp_path / "r2.mcap"
    assert (
        main(
            [
                "import-images",
                str(plain),
                "--intrinsics",
                str(calib),
                "-o",
                str(out2),
                "--rate",
                "4",
                "--start",
                "100",
                "-q",
            ]
        )
        == 0
    )
    with open_recording(out2) as rec:
        assert [f.stamp_ns for f in rec.frames()] == [
            100 * 10**9 + i * 250_000_000 for i in range(3)
        ]


def test_import_images_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "imgs"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), np.zeros((10, 10), np.uint8))
    calib = tmp_path / "cam.yaml"
    write_calibration(calib, CAM)
    assert (
        main(
            [
                "import-images",
                str(folder),
                "--intrinsics",
                str(calib),
                "-o",
                str(tmp_path / "o.mcap"),
            ]
        )
        == 1
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a.png" in err[0] and "10x10" in err[0] and "64x48" in err[0]
    assert not (tmp_path / "o.mcap").exists()  # nothing half-written
    assert (
        main(
            [
                "import-images",
                str(tmp_path / "nope"),
                "--intrinsics",
                str(calib),
                "-o",
                str(tmp_path / "o.mcap"),
            ]
        )
        == 1
    )
    assert "not a folder of images" in capsys.readouterr().err


def test_export_tf_pair_and_errors(
    make_recording: Callable[..., Spec], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = make_recording("mcap-ros2", n=4, imu=False, poses=False, tf=True)
    out = tmp_path / "tf.csv"
    assert (
        main(
            [
                "export",
                str(spec.path),
                "--tf-frames",
                "odom",
                "base",
                "--format",
                "csv",
                "-o",
                str(out),
                "-q",
            ]
        )
        == 0
    )
    assert len(out.read_text().splitlines()) == 5  # header + 4
    assert main(["export", str(spec.path), "--topic", "/tf", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "/tf is a TF topic" in err and "--tf-frames" in err
    assert main(["export", str(spec.path), "--tf-frames", "odom", "moon", "-o", str(out)]) == 1
    assert "no transform odom -> moon" in capsys.readouterr().err
