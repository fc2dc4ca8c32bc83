"""``logproc import-images DIR --intrinsics FILE [--poses FILE.tum] -o REC.mcap``.

An image folder becomes a recording: ``/camera/image/compressed`` (JPEG/PNG files are stored
as they are, other formats re-encoded as PNG), ``/camera/camera_info`` per frame, and with
``--poses`` the ground truth on ``/gt/camera_pose`` (PoseStamped, frame ``map``).

Frame times: from the file names when every name is a time (``1700000000.100.png`` in
seconds, or an integer of 16+ digits in nanoseconds, as EuRoC names them); else the TUM
poses' times when there is one pose per image; else ``--start + i / --rate``.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import RecordingError
from logproc.files import check_outputs
from logproc.geometry import NS_PER_S
from logproc.io.calibration import read_calibration
from logproc.io.container_writer import RECORDING_FORMATS
from logproc.io.images import (
    ImageDecodeError,
    ImageTooLargeError,
    check_pixels,
    compressed_size,
    encode_compressed,
)
from logproc.io.pose_files import parse_seconds, read_tum
from logproc.io.writer import RecordingWriter
from logproc.progress import Progress
from logproc.records import PoseSample

EXAMPLES = """\
  logproc import-images frames/ --intrinsics cam.yaml -o mission.mcap --rate 10
  logproc import-images frames/ --intrinsics cam.yaml --poses gt.tum -o map.mcap
  logproc import-images frames/ --intrinsics cam.yaml -o map.bag --format bag1
"""
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm")
_SECONDS = re.compile(r"^\d+\.\d+$")
_NANOS = re.compile(r"^\d{16,}$")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("images", type=Path, help="folder of images (sorted by name)")
    parser.add_argument(
        "--intrinsics",
        type=Path,
        required=True,
        metavar="FILE",
        help="camera intrinsics, YAML in the ROS camera_info format",
    )
    parser.add_argument("--poses", type=Path, metavar="FILE.tum", help="world_from_cam poses (TUM)")
    parser.add_argument(
        "-o", "--output", type=Path, required=True, metavar="REC", help="output recording"
    )
    parser.add_argument(
        "--format", choices=RECORDING_FORMATS, default="mcap-ros2", help="container"
    )
    parser.add_argument(
        "--rate", type=float, default=10.0, metavar="HZ", help="frame rate without times"
    )
    parser.add_argument(
        "--start", type=float, default=0.0, metavar="SEC", help="time of the first frame"
    )
    parser.add_argument("--frame-id", default="camera", help="header.frame_id of the images")
    parser.add_argument(
        "--topic-prefix", default="/camera", help="topic namespace (default /camera)"
    )


def _stamps_from_names(files: list[Path]) -> list[int] | None:
    stems = [f.stem for f in files]
    if all(_SECONDS.match(s) for s in stems):
        return [parse_seconds(s) for s in stems]
    if all(_NANOS.match(s) for s in stems):
        return [int(s) for s in stems]
    return None


def _decode(path: Path, data: bytes) -> NDArray[Any]:
    """An image file's pixels (OpenCV's layout); RecordingError naming it when it is empty,
    damaged, or larger than the pixel limit (checked on the header, before decoding)."""
    import cv2

    if not data:
        raise RecordingError("empty image file (0 bytes)", path=path)
    try:
        size = compressed_size(data)
        if size is not None:
            check_pixels(*size)
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except (ImageDecodeError, ImageTooLargeError) as err:
        raise RecordingError(str(err), path=path) from err
    except cv2.error as err:
        raise RecordingError(f"cannot decode image: {err.msg}", path=path) from err
    if img is None:
        raise RecordingError("cannot decode image", path=path)
    try:
        check_pixels(img.shape[1], img.shape[0])
    except ImageTooLargeError as err:
        raise RecordingError(str(err), path=path) from err
    return np.asarray(img)


def run(args: argparse.Namespace) -> int:
    import cv2

    folder: Path = args.images
    if not folder.is_dir():
        raise RecordingError("not a folder of images", path=folder)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise RecordingError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in the folder", path=folder)
    check_outputs([folder, *files, args.intrinsics, args.poses], files=[args.output], error=RecordingError)
    camera = read_calibration(args.intrinsics)
    poses: list[PoseSample] = read_tum(args.poses) if args.poses else []
    stamps = _stamps_from_names(files)
    by_stamp: dict[int, PoseSample] = {}
    if stamps is None and poses and len(poses) == len(files):
        stamps = [p.stamp_ns for p in poses]
    if stamps is None:
        if not args.rate > 0:
            raise RecordingError(f"--rate must be > 0, got {args.rate}", path=folder)
        t0 = round(args.start * NS_PER_S)
        stamps = [t0 + round(i * NS_PER_S / args.rate) for i in range(len(files))]
    if poses:
        by_stamp = {p.stamp_ns: p for p in poses}
    missing = 0
    prefix = args.topic_prefix.rstrip("/")
    with (
        RecordingWriter(
            args.output, args.format, profile_metadata={"source": "import-images"}
        ) as w,
        Progress("import", total=len(files), quiet=args.quiet) as progress,
    ):
        for path, stamp in zip(files, stamps, strict=True):
            data = path.read_bytes()
            img = _decode(path, data)
            if (img.shape[1], img.shape[0]) != (camera.width, camera.height):
                raise RecordingError(
                    f"image is {img.shape[1]}x{img.shape[0]}, the intrinsics say "
                    f"{camera.width}x{camera.height}",
                    path=path,
                    hint="give the intrinsics of these images",
                )
            suffix = path.suffix.lower()
            if suffix in (".jpg", ".jpeg", ".png"):
                fmt = "png" if suffix == ".png" else "jpeg"
            else:
                rgb = img if img.ndim == 2 else cv2.cvtColor(img[:, :, :3], cv2.COLOR_BGR2RGB)
                data, fmt = encode_compressed(np.asarray(rgb, np.uint8), "png"), "png"
            w.write_camera_info(f"{prefix}/camera_info", stamp, stamp, camera, args.frame_id)
            w.write_compressed_image(
                f"{prefix}/image/compressed", stamp, stamp, data, fmt, args.frame_id
            )
            gt = by_stamp.get(stamp)
            if poses and gt is None:
                missing += 1
            elif gt is not None:
                w.write_pose(
                    "/gt/camera_pose",
                    PoseSample(stamp, stamp, "map", args.frame_id, gt.parent_from_child),
                )
            progress.advance()
        w.write_metadata(
            "logproc.import",
            {
                "images": str(folder),
                "intrinsics": str(args.intrinsics),
                "poses": str(args.poses or ""),
            },
        )
    if missing:
        print(f"logproc: warning: {args.poses}: no pose at the time of {missing} image(s)")
    return 0
