"""Recordings in and out: readers behind :func:`open_recording`, the recording and results
writers, calibration files and pose files (TUM, KITTI, COLMAP, CSV)."""

from __future__ import annotations

from logproc.io.base import ChannelInfo, DetectedTopics, RawMessage, ReadReport, TopicInfo
from logproc.io.calibration import read_calibration, write_calibration
from logproc.io.recording import Recording, open_recording
from logproc.io.writer import RECORDING_FORMATS, RecordingFormat, RecordingWriter

__all__ = [
    "RECORDING_FORMATS",
    "ChannelInfo",
    "DetectedTopics",
    "RawMessage",
    "ReadReport",
    "Recording",
    "RecordingFormat",
    "RecordingWriter",
    "TopicInfo",
    "open_recording",
    "read_calibration",
    "write_calibration",
]
