"""Cost of logging to Rerun, measured within one run: per-frame time and .rrd bytes per frame
for JPEG-compressed vs raw images, and the IMU bulk path (send_columns).

Frames: a recording's camera images (``--recording``, e.g. a ../shared/bench query), else
synthetic 640x480 RGB frames (smooth texture + noise); 200 keypoints per frame; 100 Hz IMU.
Prints ratios so the figures compare across machines.

    python benchmarks/viz_logging.py [--recording ../shared/bench/pool_survey/query.mcap]
                                     [--frames 60] [--imu 20000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from logproc.geometry import Camera, Pose
from logproc.records import Frame, ImuSample, LocalizationResult, LocalizationStatus
from logproc.viz.log import RerunLogger

T0 = 1_700_086_400_000_000_000


def _frames(n: int, recording: str | None) -> list[Frame]:
    if recording:
        from logproc.io import open_recording

        out = []
        for frame in open_recording(recording).frames():
            out.append(frame)
            if len(out) >= n:
                break
        return out
    rng = np.random.default_rng(0)
    cam = Camera(640, 480, 500.0, 500.0, 319.5, 239.5)
    y, x = np.mgrid[0:480, 0:640]
    smooth = np.stack([np.sin(x / 23.0 + k) * np.cos(y / 17.0 - k) for k in range(3)], axis=2)
    frames = []
    for i in range(n):
        noise = rng.normal(0.0, 12.0, (480, 640, 3))
        img = np.clip(127 + 90 * np.roll(smooth, 3 * i, axis=1) + noise, 0, 255).astype(np.uint8)
        frames.append(Frame(i, T0 + i * 10**8, T0 + i * 10**8, "/cam", "camera", img, cam))
    return frames


def _run(path: Path, frames: list[Frame], jpeg: int | None) -> tuple[float, int]:
    rng = np.random.default_rng(1)
    kp = rng.random((200, 2)) * [639, 479]
    t = time.perf_counter()
    with RerunLogger(rrd_path=path, jpeg_quality=jpeg) as lg:
        for f in frames:
            r = LocalizationResult(
                f.index,
                f.stamp_ns,
                f.log_time_ns,
                LocalizationStatus.ANCHOR,
                80,
                200,
                "global_match",
                Pose.from_quat_xyzw([0, 0, 0, 1], [f.index * 0.1, 0, 0]),
            )
            lg.log_frame(f, r, keypoints_xy=kp, inlier_keypoints_xy=kp[:80])
    return (time.perf_counter() - t) / len(frames), path.stat().st_size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--imu", type=int, default=20_000)
    parser.add_argument("--recording", help="take the frames from this recording")
    args = parser.parse_args()
    frames = _frames(args.frames, args.recording)
    with tempfile.TemporaryDirectory() as tmp:
        _run(Path(tmp) / "warmup.rrd", frames[:3], 85)
        jpg_s, jpg_b = _run(Path(tmp) / "jpeg.rrd", frames, 85)
        raw_s, raw_b = _run(Path(tmp) / "raw.rrd", frames, None)
        imu = [
            ImuSample(T0 + k * 10**7, T0 + k * 10**7, "imu", np.zeros(3), np.array([0, 0, 9.81]))
            for k in range(args.imu)
        ]
        t = time.perf_counter()
        with RerunLogger(rrd_path=Path(tmp) / "imu.rrd") as lg:
            lg.log_imu(imu)
        imu_s = time.perf_counter() - t
        imu_b = (Path(tmp) / "imu.rrd").stat().st_size
    h, w = frames[0].image.shape[:2]
    source = args.recording or "synthetic"
    print(f"frames: {len(frames)} x {w}x{h} from {source}, 200 keypoints")
    n = len(frames)
    print(f"jpeg q85: {jpg_s * 1e3:.1f} ms/frame, {jpg_b / n / 1e3:.1f} kB/frame")
    print(f"raw     : {raw_s * 1e3:.1f} ms/frame, {raw_b / n / 1e3:.1f} kB/frame")
    print(f"raw/jpeg: time x{raw_s / jpg_s:.2f}, size x{raw_b / jpg_b:.1f}")
    print(
        f"imu: {args.imu} samples in {imu_s * 1e3:.1f} ms ({imu_s / args.imu * 1e6:.2f} us/sample),"
        f" {imu_b / args.imu:.1f} B/sample"
    )


if __name__ == "__main__":
    main()
