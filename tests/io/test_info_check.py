"""``logproc info --check`` on recordings with no camera, several cameras, only poses or TF."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from io_fixtures import CAM, DT, T0, image, pose

from logproc.cli import main
from logproc.geometry import Pose
from logproc.io import RecordingWriter
from logproc.records import ImuSample, PoseSample


def _info(capsys: pytest.CaptureFixture[str], path: Path, *extra: str) -> dict[str, object]:
    assert main(["info", str(path), "--check", "--json", "-q", *extra]) == 0
    out: dict[str, object] = json.loads(capsys.readouterr().out)
    return out


def test_pose_only(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "poses.mcap"
    with RecordingWriter(path, "mcap-ros2") as w:
        for i in range(5):
            w.write_pose("/gt/pose", PoseSample(T0 + i * DT, T0 + i * DT, "map", "", pose(i)))
        w.write_pose("/gt/pose", PoseSample(T0 + 4 * DT, T0 + 5 * DT, "map", "", pose(5)))
    s = _info(capsys, path)
    assert s["check"] == {"/gt/pose": {"role": "poses", "messages": 6, "decoded": 5, "corrupt": 0}}
    assert s["decoded_frames"] is None
    assert s["report"]["duplicate_stamps"] == {"/gt/pose": 1}  # type: ignore[index]
    assert main(["info", str(path), "--check", "-q"]) == 0
    out = capsys.readouterr()
    assert "/gt/pose  poses       5/6 decoded" in out.out
    assert "/gt/pose: 1 message(s) with a duplicate header stamp skipped" in out.err


def test_tf_only(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "tf.bag"
    with RecordingWriter(path, "bag1") as w:
        offset = Pose(np.eye(3), np.array([0.0, 0.0, 0.5]))
        w.write_tf("/tf_static", [PoseSample(T0, T0, "base", "camera", offset)], static=True)
        for i in range(4):
            t = T0 + i * DT
            w.write_tf("/tf", [PoseSample(t, t, "odom", "base", pose(i))])
    s = _info(capsys, path)
    assert s["check"] == {
        "/tf": {"role": "tf", "messages": 4, "decoded": 4, "corrupt": 0},
        "/tf_static": {"role": "tf", "messages": 1, "decoded": 1, "corrupt": 0},
    }
    assert s["warnings"] == []


def test_stereo_with_imu(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two cameras (T265-like): both are decoded, neither is picked, nothing is an error."""
    path = tmp_path / "stereo.mcap"
    with RecordingWriter(path, "mcap-protobuf") as w:
        for i in range(3):
            t = T0 + i * DT
            for side in ("left", "right"):
                w.write_camera_info(f"/{side}/camera_info", t, t, CAM, side)
                w.write_image(f"/{side}/image", t, t, image(i), side, encoding="jpeg")
            imu = ImuSample(t, t, "imu", np.zeros(3), np.array([0.0, 0.0, 9.81]))
            w.write_imu("/imu", imu)
        w.write_compressed_image("/right/image", T0 + 3 * DT, T0 + 3 * DT, b"\xff\xd8junk", "jpeg", "right")
    s = _info(capsys, path)
    check = s["check"]
    assert check["/left/image"] == {"role": "camera", "messages": 3, "decoded": 3, "corrupt": 0}  # type: ignore[index]
    assert check["/right/image"] == {"role": "camera", "messages": 4, "decoded": 3, "corrupt": 1}  # type: ignore[index]
    assert check["/imu"]["decoded"] == 3 and check["/left/camera_info"]["decoded"] == 3  # type: ignore[index]
    assert s["detected"]["camera"] is None and s["decoded_frames"] is None  # type: ignore[index]
    assert s["report"]["corrupt_frames"] == 1  # type: ignore[index]
    s = _info(capsys, path, "--camera-topic", "/left/image")
    assert s["decoded_frames"] == 3


def test_a_camera_without_a_decodable_frame_is_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.mcap"
    with RecordingWriter(path, "mcap-ros2") as w:
        w.write_pose("/gt/pose", PoseSample(T0, T0, "map", "", pose(0)))
        for i in range(2):
            w.write_compressed_image("/cam", T0 + i, T0 + i, b"\xff\xd8junk", "jpeg", "camera")
    assert main(["info", str(path), "--check", "-q"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"logproc: error: {path}: /cam: all 2 frames are corrupt"]
