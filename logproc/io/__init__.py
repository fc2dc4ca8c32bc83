"""Recordings in and out: readers behind :func:`open_recording`, the recording and results writers,
and pose files (TUM, KITTI, COLMAP, CSV)."""

from __future__ import annotations

from logproc.io.writer import RECORDING_FORMATS, RecordingFormat, RecordingWriter

__all__ = ["RECORDING_FORMATS", "RecordingFormat", "RecordingWriter"]
