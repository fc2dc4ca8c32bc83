"""``logproc features`` and ``logproc match`` on a recording written with logproc's writer."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from numpy.typing import NDArray

from logproc.cli import main
from logproc.geometry import Camera
from logproc.io import RecordingWriter

H_STEP = np.array([[1.0, 0.02, 6.0], [-0.02, 1.0, 3.0], [0.0, 0.0, 1.0]])


def scene(width: int = 320, height: int = 240) -> NDArray[np.uint8]:
    rng = np.random.default_rng(11)
    img = np.zeros((height, width), np.float32)
    for sigma in (1.5, 4.0, 10.0):
        img += cv2.GaussianBlur(rng.random((height, width)).astype(np.float32), (0, 0), sigma) * sigma
    img = (img - img.min()) / (img.max() - img.min()) * 255
    for _ in range(50):
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        cv2.circle(img, (x, y), int(rng.integers(3, 15)), float(rng.integers(0, 256)), -1)
    return np.asarray(np.clip(img, 0, 255), np.uint8)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four frames of a slowly moving camera over a textured scene, ROS 2 MCAP."""
    path = tmp_path_factory.mktemp("rec") / "walk.mcap"
    camera = Camera(320, 240, 300.0, 300.0, 159.5, 119.5)
    base = scene()
    H = np.eye(3)
    with RecordingWriter(path, "mcap-ros2") as writer:
        for i in range(4):
            stamp = 1_700_000_000_000_000_000 + i * 100_000_000
            image = np.asarray(cv2.warpPerspective(base, H, (320, 240), borderMode=cv2.BORDER_REFLECT), np.uint8)
            writer.write_camera_info("/camera/camera_info", stamp, stamp, camera, "camera")
            writer.write_image("/camera/image/compressed", stamp, stamp, image, "camera", encoding="png")
            H = H_STEP @ H
    return path


def test_features_command_extracts_resumes_and_refuses_other_configs(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "feats.h5"
    base = ["features", str(recording), "-o", str(out), "-q"]
    args = [*base, "--max-keypoints", "128"]
    assert main(args) == 0
    first = capsys.readouterr().out
    assert "4 frames (4 extracted, 0 already cached)" in first and "ms/frame" in first
    with h5py.File(out, "r") as f:
        assert len(f) == 4
        group = f["1700000000100000000"]
        assert group["descriptors"].shape[0] == 64 and group["keypoints"].shape[0] <= 128
    assert main(args) == 0
    assert "(0 extracted, 4 already cached)" in capsys.readouterr().out
    # another configuration into the same file: one line, exit 1
    assert main([*base, "--max-keypoints", "64"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("logproc: error: ") and str(out) in err and "\n" not in err
    assert main([*base, "--max-keypoints", "64", "--overwrite"]) == 0
    assert "(4 extracted" in capsys.readouterr().out


def test_features_command_default_output_is_named_after_the_config(
    recording: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["features", str(recording), "--extractor", "sift", "--max-keypoints", "100", "-q"]) == 0
    assert (tmp_path / "walk.features-sift-100.h5").is_file()
    capsys.readouterr()


def test_match_command_reports_matches_and_inliers(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "m.json"
    assert main(["match", str(recording), "--frames", "0", "1", "--model", "homography", "--json", str(out), "-q"]) == 0
    text = capsys.readouterr().out
    assert "0 1: keypoints" in text and "inliers" in text
    result = json.loads(out.read_text())
    pair = result["pairs"][0]
    assert result["matcher"] == "lighterglue"
    assert pair["matches"] > 50 and pair["inliers"] > 0.8 * pair["matches"]
    # two recordings (here the same one twice) and a pairs file
    pairs = tmp_path / "pairs.txt"
    pairs.write_text("# frame of A, frame of B\n0 2\n3 3\n")
    assert main(["match", str(recording), str(recording), "--pairs", str(pairs), "--extractor", "sift", "-q"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith(("0 2:", "3 3:"))]
    assert len(lines) == 2


def test_match_command_bad_input_is_one_line(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pairs = tmp_path / "pairs.txt"
    pairs.write_text("0 1\n0 x\n")
    assert main(["match", str(recording), "--pairs", str(pairs), "-q"]) == 1
    err = capsys.readouterr().err
    assert "line 2" in err and str(pairs) in err and err.count("\n") == 1
    assert main(["match", str(recording), "--frames", "0", "9", "-q"]) == 1
    assert "no frame 9" in capsys.readouterr().err
