"""``logproc enhancer train`` / ``logproc enhancer info`` / ``logproc enhance`` end to end."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from numpy.typing import NDArray

from logproc.cli import main
from logproc.geometry import Camera
from logproc.io import RecordingWriter, open_recording
from logproc.models.enhancer import load_checkpoint

T0 = 1_700_000_000_000_000_000


@pytest.fixture(autouse=True)
def _few_threads() -> None:
    torch.set_num_threads(1)


def _scene(height: int, width: int, seed: int) -> NDArray[np.uint8]:
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), np.float32)
    for octave in range(1, 6):
        coarse = rng.uniform(0, 1, (2**octave + 1, 2**octave + 1, 3)).astype(np.float32)
        img += cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC) / octave
    img = (img - img.min()) / (img.max() - img.min())
    murky = img * [0.25, 0.55, 0.6] + np.array([0.05, 0.35, 0.4]) * [0.75, 0.45, 0.4]
    return np.clip(murky * 255 + 0.5, 0, 255).astype(np.uint8)


def _recording(path: Path, fmt: str = "mcap-ros2", frames: int = 4) -> Path:
    camera = Camera(224, 160, 160.0, 160.0, 111.5, 79.5)
    topic = "/camera/image/compressed" if fmt == "mcap-ros2" else "/camera/image"
    info = "/camera/camera_info" if fmt == "mcap-ros2" else "/camera/calibration"
    with RecordingWriter(path, fmt) as w:  # type: ignore[arg-type]
        for i in range(frames):
            t = T0 + i * 100_000_000
            w.write_camera_info(info, t, t, camera, "camera")
            w.write_image(topic, t, t, _scene(160, 224, i), "camera")
    return path


def test_train_info_and_enhance_end_to_end(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = _recording(tmp_path / "mission.mcap")
    model = tmp_path / "enh.pt"
    argv = ["enhancer", "train", str(rec), "-o", str(model), "--epochs", "1", "--crop", "128"]
    argv += ["--steps-per-epoch", "2", "--max-keypoints", "64", "--device", "cpu", "--quiet"]
    argv += [
        "--validation-pairs",
        "3",
        "--clamp",
        "--no-resample-noise",
        "--residual-form",
        "affine",
    ]
    assert main(argv) == 0
    ck = load_checkpoint(model)
    assert ck.epoch == 1 and ck.data.frame_count == 4
    assert ck.data.recordings[0].path == str(rec) and len(ck.data.recordings[0].sha256) == 64
    assert ck.train_config["crop"] == 128 and ck.train_config["max_keypoints"] == 64
    assert ck.train_config["clamp"] is True and ck.train_config["validation_pairs"] == 3
    assert ck.train_config["resample_noise"] is False and ck.model_config.output == "affine"
    assert [int(row["epoch"]) for row in ck.validation] == [0, 1]  # the identity, then epoch 1
    assert ck.best_epoch in (0, 1)
    assert main(argv) == 0  # finished: resumes to nothing

    capsys.readouterr()
    assert main(["enhancer", "info", str(model)]) == 0
    shown = capsys.readouterr().out
    assert "epoch 1" in shown and "4 frames" in shown
    assert "validation per epoch" in shown and "inference: " in shown

    # the default filter form starts from the identity or a blur, whichever validates best
    argv = ["enhancer", "train", str(rec), "--epochs", "0", "--validation-pairs", "2", "-q"]
    assert main([*argv, "-o", str(tmp_path / "f.pt")]) == 0
    chosen = load_checkpoint(tmp_path / "f.pt")
    assert [row["initial_sigma"] for row in chosen.validation] == [0.0, 0.7, 1.5, 3.0]
    assert main([*argv, "-o", str(tmp_path / "n.pt"), "--no-select-initial-filter"]) == 0
    plain = load_checkpoint(tmp_path / "n.pt")
    assert plain.train_config["select_initial_filter"] is False and len(plain.validation) == 1
    capsys.readouterr()
    assert main(["enhancer", "info", str(tmp_path / "f.pt")]) == 0
    assert "training started from: it is used" in capsys.readouterr().out

    out = tmp_path / "enhanced.mcap"
    assert main(["enhance", str(rec), "-o", str(out), "--model", str(model), "-q"]) == 0
    with open_recording(out, camera_topic="/camera/image/enhanced") as result:
        topics = {t.name: t.count for t in result.topics()}
        enhanced = list(result.frames())
    assert topics["/camera/image/compressed"] == 4  # originals copied through
    assert topics["/camera/camera_info"] == 4
    assert topics["/camera/image/enhanced"] == 4
    with open_recording(rec) as original:
        stamps = [(f.stamp_ns, f.log_time_ns) for f in original.frames()]
    assert [(f.stamp_ns, f.log_time_ns) for f in enhanced] == stamps
    assert enhanced[0].image.shape == (160, 224, 3)


def test_enhance_with_clahe_keeps_a_foxglove_recording_foxglove(tmp_path: Path) -> None:
    rec = _recording(tmp_path / "fox.mcap", fmt="mcap-protobuf", frames=2)
    out = tmp_path / "out.mcap"
    assert main(["enhance", str(rec), "-o", str(out), "--method", "clahe", "-q"]) == 0
    with open_recording(out, camera_topic="/camera/image/enhanced") as result:
        by_topic = {t.name: t for t in result.topics()}
        frames = list(result.frames())
    assert by_topic["/camera/image/enhanced"].msgtype == by_topic["/camera/image"].msgtype
    assert len(frames) == 2
    with open_recording(rec) as original:
        raw = next(iter(original.frames())).image
    assert frames[0].image.std() > raw.std()  # CLAHE stretched the murky contrast


def test_bad_inputs_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = _recording(tmp_path / "m.mcap", frames=1)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"nope")
    assert main(["enhance", str(rec), "-o", str(tmp_path / "o.mcap"), "--model", str(junk)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("logproc: error:") and "junk.pt" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o.mcap").exists()
    assert main(["enhance", str(rec), "-o", str(rec), "--method", "clahe"]) == 1
    assert "overwrite" in capsys.readouterr().err
    bad = ["enhancer", "train", str(rec), "-o", str(tmp_path / "e.pt"), "--crop", "100"]
    assert main(bad) == 1
    assert "multiple of 32" in capsys.readouterr().err


def test_prepare_enhancer_trains_once_for_a_recipe(tmp_path: Path) -> None:
    from logproc.frontend.enhance.apply import LearnedEnhancer, NoEnhancer, prepare_enhancer
    from logproc.frontend.enhance.train import TrainConfig

    rec = _recording(tmp_path / "map.mcap", frames=3)
    config = TrainConfig(
        epochs=1, crop=128, steps_per_epoch=2, max_keypoints=64, device="cpu", max_frames=None
    )
    assert isinstance(prepare_enhancer("none"), NoEnhancer)
    work = tmp_path / "cache"
    work.mkdir()
    learned = prepare_enhancer(
        "learned", None, train_on=[rec], work_dir=work, train_config=config, quiet=True
    )
    assert isinstance(learned, LearnedEnhancer)
    files = list(work.glob("enhancer-*.pt"))
    assert len(files) == 1 and files[0].name == f"enhancer-{config.fingerprint()}.pt"
    mtime = files[0].stat().st_mtime_ns
    again = prepare_enhancer(
        "learned", None, train_on=[rec], work_dir=work, train_config=config, quiet=True
    )
    assert files[0].stat().st_mtime_ns == mtime  # reused, not retrained
    given = prepare_enhancer("learned", files[0])
    assert isinstance(given, LearnedEnhancer) and given.model_path == files[0]
    image = _scene(160, 224, 9)
    assert np.array_equal(again.enhance(image), learned.enhance(image))
