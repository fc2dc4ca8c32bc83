"""The recording options every command shares: ``add_recording_options``, then
``read_options`` (a :class:`ReadOptions`) or ``open_from_args``.

For subcommands that read a recording (``info``, the pipeline's commands): topics, intrinsics,
time range and decimation, with the same names everywhere.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from logproc.errors import RecordingError
from logproc.io.extrinsics import Extrinsic, is_keyword
from logproc.io.images import MAX_IMAGE_PIXELS
from logproc.io.pose_files import parse_seconds
from logproc.io.recording import ReadOptions, Recording

EXTRINSIC_HELP = (
    "body_from_cam of the map poses: auto (default: the /tf_static chain from the poses' frame "
    "to the camera frame, when they differ), none (the poses are the camera's), tf:FRAME (the "
    "poses are FRAME's: /tf_static FRAME -> camera), or a YAML file with translation_xyz: "
    "[x, y, z] and quat_xyzw: [x, y, z, w]"
)
IMU_EXTRINSIC_HELP = (
    "imu_from_cam, whose rotation turns IMU vectors into the camera's axes: auto (default: "
    "/tf_static between the IMU's frame and the camera frame), none (the IMU axes are the "
    "camera's), tf:FRAME, or a YAML file as for --extrinsic"
)


def add_extrinsic_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--extrinsic`` and ``--imu-extrinsic`` (also for commands without the other recording
    options, e.g. ``run``)."""
    parser.add_argument("--extrinsic", metavar="auto|none|tf:FRAME|FILE", help=EXTRINSIC_HELP)
    parser.add_argument("--imu-extrinsic", metavar="auto|none|tf:FRAME|FILE", help=IMU_EXTRINSIC_HELP)


def extrinsics_from(args: argparse.Namespace) -> tuple[Extrinsic, Extrinsic]:
    """The (map poses, IMU) extrinsics of :func:`add_extrinsic_options` (auto when absent); a
    bad file is a RecordingError naming it."""
    return (
        Extrinsic.parse(getattr(args, "extrinsic", None), "--extrinsic"),
        Extrinsic.parse(getattr(args, "imu_extrinsic", None), "--imu-extrinsic"),
    )


def extrinsic_files(args: argparse.Namespace) -> list[Path]:
    """The extrinsic files among ``--extrinsic`` / ``--imu-extrinsic`` (inputs outputs must
    not overwrite)."""
    out = []
    for key in ("extrinsic", "imu_extrinsic"):
        value = getattr(args, key, None)
        if value is not None and not is_keyword(str(value)):
            out.append(Path(str(value).strip()))
    return out


def add_recording_options(
    parser: argparse.ArgumentParser, *, decimation: bool = True, extrinsics: bool = False
) -> None:
    """The recording options; with ``extrinsics`` also ``--extrinsic`` / ``--imu-extrinsic``
    (for the commands that use map poses or the IMU)."""
    g = parser.add_argument_group("recording")
    g.add_argument("--camera-topic", metavar="TOPIC", help="image topic (default: the only one)")
    g.add_argument(
        "--camera-info-topic", metavar="TOPIC", help="CameraInfo / CameraCalibration topic"
    )
    g.add_argument(
        "--calibration",
        metavar="FILE",
        type=Path,
        help="intrinsics as a YAML file in the ROS camera_info format "
        "(image_width, image_height, camera_matrix, distortion_model, distortion_coefficients); "
        "wins over the recording's camera-info topic",
    )
    g.add_argument("--imu-topic", metavar="TOPIC", help="sensor_msgs/Imu topic")
    g.add_argument("--pose-topic", metavar="TOPIC", help="pose topic (PoseStamped, Odometry, ...)")
    g.add_argument(
        "--tf-frames", nargs=2, metavar=("PARENT", "CHILD"), help="poses from TF: parent_from_child"
    )
    g.add_argument(
        "--time-range",
        nargs=2,
        metavar=("START", "END"),
        help="log_time range [START, END) in absolute seconds (as `logproc info` prints them)",
    )
    if decimation:
        g.add_argument("--every-nth", type=int, default=1, metavar="N", help="keep every Nth frame")
        g.add_argument(
            "--max-rate", type=float, metavar="HZ", help="keep at most HZ frames per second"
        )
    g.add_argument(
        "--max-image-pixels",
        type=int,
        default=MAX_IMAGE_PIXELS,
        metavar="N",
        help="refuse frames larger than N pixels before decoding them (default: %(default)s)",
    )
    g.add_argument(
        "--strict-stamps",
        action="store_true",
        help="fail on duplicate or out-of-order header stamps (default: skip duplicates, count both)",
    )
    if extrinsics:
        add_extrinsic_options(g)


def read_options(args: argparse.Namespace, path: str | Path | None = None) -> ReadOptions:
    """The :class:`ReadOptions` of :func:`add_recording_options` (and ``--poses``, where a
    command has it); ``path`` names the recording in errors."""
    start_ns = end_ns = None
    time_range = getattr(args, "time_range", None)
    if time_range:
        try:
            start_ns, end_ns = (parse_seconds(str(v)) for v in time_range)
        except ValueError as err:
            raise RecordingError(f"--time-range needs two times in seconds, got {time_range}", path=path) from err
        if end_ns <= start_ns:
            raise RecordingError(f"--time-range end {time_range[1]} is not after {time_range[0]}", path=path)
    tf = getattr(args, "tf_frames", None)
    extrinsic, imu_extrinsic = extrinsics_from(args)
    try:
        return ReadOptions(
            camera_topic=getattr(args, "camera_topic", None),
            camera_info_topic=getattr(args, "camera_info_topic", None),
            calibration_file=getattr(args, "calibration", None),
            imu_topic=getattr(args, "imu_topic", None),
            pose_topic=getattr(args, "pose_topic", None),
            tf_frames=None if tf is None else (tf[0], tf[1]),
            pose_file=getattr(args, "poses", None),
            start_ns=start_ns,
            end_ns=end_ns,
            every_nth=getattr(args, "every_nth", 1) or 1,
            max_rate_hz=getattr(args, "max_rate", None),
            strict_stamps=bool(getattr(args, "strict_stamps", False)),
            max_image_pixels=getattr(args, "max_image_pixels", MAX_IMAGE_PIXELS),
            extrinsic=extrinsic,
            imu_extrinsic=imu_extrinsic,
        )
    except RecordingError as err:
        raise RecordingError(err.message, path=path) from err


def open_from_args(path: str | Path, args: argparse.Namespace) -> Recording:
    """Open ``path`` with the options of :func:`add_recording_options`."""
    return read_options(args, path).open(path)
