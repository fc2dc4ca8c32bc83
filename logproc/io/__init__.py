"""Recordings in and out: readers behind :func:`open_recording`, the recording and results
writers, calibration files, extrinsic files and pose files (TUM, KITTI, COLMAP, CSV)."""

from __future__ import annotations

from logproc.io.base import (
    ChannelInfo,
    DetectedTopics,
    DroppedFrame,
    RawMessage,
    ReadReport,
    TopicInfo,
)
from logproc.io.calibration import read_calibration, write_calibration
from logproc.io.container_writer import RECORDING_FORMATS, RecordingFormat
from logproc.io.extrinsics import Extrinsic, read_extrinsic, write_extrinsic
from logproc.io.pose_files import (
    POSE_FILE_FORMATS,
    read_colmap_images,
    read_csv,
    read_kitti,
    read_tum,
    write_colmap_images,
    write_csv,
    write_kitti,
    write_poses,
    write_tum,
)
from logproc.io.recording import Recording, open_recording
from logproc.io.results import read_results, write_results
from logproc.io.writer import RecordingWriter

__all__ = [
    "POSE_FILE_FORMATS",
    "RECORDING_FORMATS",
    "ChannelInfo",
    "DetectedTopics",
    "DroppedFrame",
    "Extrinsic",
    "RawMessage",
    "ReadReport",
    "Recording",
    "RecordingFormat",
    "RecordingWriter",
    "TopicInfo",
    "open_recording",
    "read_calibration",
    "read_colmap_images",
    "read_csv",
    "read_extrinsic",
    "read_kitti",
    "read_results",
    "read_tum",
    "write_calibration",
    "write_colmap_images",
    "write_csv",
    "write_extrinsic",
    "write_kitti",
    "write_poses",
    "write_results",
    "write_tum",
]
